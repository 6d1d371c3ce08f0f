"""Run geometry and plot data for the Rerun layer, in numpy only (no Rerun here).

``twin.viz`` logs what these compute; ``twin.experiments.trajectory`` draws its PNG from them too.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from twin.experiments.runlog import PA2KPA, RAD2DEG, RunRecord
from twin.plant import plate_normals  # noqa: F401  (the viz layer's name for it)

HIST_EDGES_DEG = np.arange(-10.0, 10.5, 1.0)  # 20 bins of 1 deg, as in the paper's figure 8
HIST_CENTRES_DEG = 0.5 * (HIST_EDGES_DEG[:-1] + HIST_EDGES_DEG[1:])
RUN_COLORS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (255, 127, 14), (148, 103, 189),
              (140, 86, 75), (227, 119, 194), (23, 190, 207)]  # fmt: skip
CHAMBER_COLORS = [(230, 25, 75), (245, 130, 48), (210, 190, 40), (60, 180, 75), (0, 130, 200),
                  (145, 30, 180)]  # fmt: skip
GREY, AMBER = (128, 128, 128), (250, 200, 60)
# viridis at 0, 1/4, 1/2, 3/4, 1: chamber colour from 0 (dark purple) to p_max (yellow)
_CMAP = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)


# SI units of the controllers' signals that carry none in their name (controllers' signals())
SIGNAL_SI_UNITS = {
    "s": "rad",  # SMC sliding variable (units of c3 x rad)
    "d_hat": "rad",
    "e": "rad",
    "u_eq": "Pa",
    "u_sw": "Pa",
    "u_cmd": "Pa",
    "u_applied": "Pa",
    "u_raw": "Pa",
    "sigma": "rad/s",  # PID sliding variable
    "integral": "rad s",
}
_DISPLAY = {
    "rad": ("_deg", RAD2DEG, "deg"),
    "Pa": ("_kpa", PA2KPA, "kPa"),
    "rad/s": ("_deg_per_s", RAD2DEG, "deg/s"),
    "rad s": ("_deg_s", RAD2DEG, "deg s"),
}


def _signal_plot_name(key: str) -> tuple[str, float]:
    """Plot name and scale of a controller signal in SI: ``*_rad`` shown in deg, ``*_pa`` in kPa,
    an unsuffixed known signal (``s``, ``d_hat``, ...) by ``SIGNAL_SI_UNITS``."""
    for si, unit, scale in (("_rad", "_deg", RAD2DEG), ("_pa", "_kpa", PA2KPA)):
        if key.endswith(si):
            return key[: -len(si)] + unit, scale
    base = key.rsplit("board_", 1)[-1]
    if base in SIGNAL_SI_UNITS:
        suffix, scale, _ = _DISPLAY[SIGNAL_SI_UNITS[base]]
        return key + suffix, scale
    return key, 1.0


def plot_title(plot: str) -> str:
    """A panel title with its unit: ``d_hat_deg`` -> "d_hat [deg]"."""
    for suffix, _, unit in sorted(_DISPLAY.values(), key=lambda v: -len(v[0])):
        if plot.endswith(suffix):
            return f"{plot[: -len(suffix)]} [{unit}]"
    return f"{plot} [-]"


def entity_name(name: str) -> str:
    """A run name as one entity-path part: letters, digits, ``_-.`` kept, the rest ``_``."""
    return "".join(c if c.isalnum() or c in "_-." else "_" for c in name) or "_"


def _event_level(text: str) -> str:
    s = text.lower()
    if "fault" in s or "error" in s:
        return "ERROR"
    return "WARN" if ("overrun" in s or "warn" in s or "stale" in s) else "INFO"


# --- geometry (no Rerun) -------------------------------------------------------------------------
def pressure_colors(p_pa: Any, p_max_pa: float) -> np.ndarray:
    """RGBA uint8 colours (viridis) of pressures from 0 to ``p_max_pa``; shape (..., 4)."""
    x = np.clip(np.nan_to_num(np.asarray(p_pa, float)) / max(p_max_pa, 1e-9), 0.0, 1.0) * 4.0
    i = np.minimum(x.astype(int), 3)
    f = (x - i)[..., None]
    rgb = _CMAP[i] * (1.0 - f) + _CMAP[i + 1] * f
    return np.concatenate([rgb, np.full((*rgb.shape[:-1], 1), 255.0)], axis=-1).astype(np.uint8)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a0, a1, a2, b0, b1, b2 = a[..., 0], a[..., 1], a[..., 2], b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _rotate(q_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions (..., 4) wxyz (broadcasting)."""
    w, u = q_wxyz[..., :1], q_wxyz[..., 1:]
    c = _cross(u, v)
    return v + 2.0 * w * c + 2.0 * _cross(u, c)


def chamber_points(run: RunRecord) -> np.ndarray:
    """(T, 6, n_disks + 2, 3) points of each chamber: on the base (z = 0), at each disk's frame
    and at the plate's frame (its lower face), at the chamber radius and azimuth.

    Body frames follow ``twin/physics/body.py``: each body's frame is its lower face, the body
    extends along its local +z.
    """
    g, names = run.meta["geometry"], list(run.body_names)
    idx = [i for i, n in enumerate(names) if n.startswith("disk")] + [names.index("plate")]
    az, rc = np.asarray(g["chamber_azimuth_rad"], float), float(g["chamber_radius_m"])
    off = np.stack([rc * np.cos(az), rc * np.sin(az), np.zeros_like(az)], axis=-1)  # (6, 3)
    on_bodies = run.body_pos[:, idx][:, None] + _rotate(
        run.body_quat[:, idx][:, None], off[:, None]
    )
    base = np.broadcast_to(off[None, :, None, :], (len(run.t_s), az.size, 1, 3))
    return np.concatenate([base, on_bodies], axis=2)


def segment_lengths(run: RunRecord) -> np.ndarray:
    """Length [m] of each disk's segment: from its frame to the next body's, at t = 0."""
    names = list(run.body_names)
    idx = [i for i, n in enumerate(names) if n.startswith("disk")] + [names.index("plate")]
    return np.linalg.norm(np.diff(run.body_pos[0, idx], axis=0), axis=-1)


def _height(geometry: dict | None) -> float:
    """The robot's height [m] from its geometry (length of the top-plate normal arrow)."""
    g = geometry or {}
    if "segment_length_m" in g and "n_disks" in g:
        return float(g["segment_length_m"]) * float(g["n_disks"])
    return 0.1


def angle_histogram(signed_angle_rad: Any) -> np.ndarray:
    """Counts of the signed angle in 1 deg bins over [-10, 10] deg."""
    a = np.asarray(signed_angle_rad, float) * RAD2DEG
    return np.histogram(a[np.isfinite(a)], bins=HIST_EDGES_DEG)[0]
