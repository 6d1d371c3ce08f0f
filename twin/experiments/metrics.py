"""Deactuation metrics, defined once (the CLI's JSON uses these names).

Angles are measured from the reference: e = theta - theta_ref, and the release angle sets the sign
(the side the robot starts on is "positive"). All inputs SI (s, rad); outputs in the units their
names say (deg, s, deg s).

- ``release_angle_deg``: the angle at release;
- ``swing_deg``: max angle minus min angle after release (the paper's "vibration amplitude");
- ``overshoot_deg``: how far the angle goes past the reference on the far side (0 if never);
- ``residual_vibration_deg``: peak-to-peak angle after the first crossing of the reference
  (0 if it never crosses);
- ``settled``: whether |e| is inside 2% of |release angle| at the end of the record;
- ``settling_time_s``: the last time after release that |e| exceeds 2% of |release angle|
  (0 if it never does; ``None`` if the run never settles: still outside at the end);
- ``settling_time_1deg_s``: the same for a fixed +-1 deg band (``None`` if never inside);
- ``iae_deg_s``: integral of |e| after release (trapezoidal);
- ``share_below_zero``: share of samples after release on the far side of the reference;
- ``histogram_counts``: counts of e in [-10, 10] deg with 1 deg bins (the paper's figure 8).

Closed-loop checks (issue 20), defined here once for ``metrics.json`` and the robustness JSON:

- ``limit_cycle_metrics``: peak-to-peak angle [deg] and valve switches per second over the last
  ``LIMIT_CYCLE_WINDOW_S`` of the record; a limit cycle is a swing above 1 deg there that keeps
  70 % of the window before's (sustained, not a slow decay) or valves switching above 5/s;
- ``impedance_tracking_rms_deg``: RMS [deg] of the angle minus the eq. 7 free response started
  at rest from the release angle, over the first ``IMPEDANCE_WINDOW_S`` after the release
  (samples k0 .. k0 + n, n = window / dt);
- ``beats_open_loop``: a metric beats open loop's on the same plant only by a relative margin
  (``BEAT_MARGINS``), so a verdict does not flip on tenths of a degree near the limit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

RAD2DEG = 180.0 / math.pi
METRIC_NAMES = (
    "release_angle_deg",
    "swing_deg",
    "overshoot_deg",
    "residual_vibration_deg",
    "settling_time_s",
    "settling_time_1deg_s",
    "iae_deg_s",
    "share_below_zero",
)
HISTOGRAM_EDGES_DEG = np.arange(-10.0, 10.0 + 0.5, 1.0)
LIMIT_CYCLE_WINDOW_S = 0.5  # the end of the record the detector looks at [s]
LIMIT_CYCLE_P2P_DEG = 1.0  # peak-to-peak angle above this there: still swinging [deg]
LIMIT_CYCLE_SWITCHES_PER_S = 5.0  # valve switches above this there: valves chattering [1/s]
# a swing above LIMIT_CYCLE_P2P_DEG is sustained (not a slow decay of a lightly damped robot)
# when it keeps this share of the peak to peak of the window before
LIMIT_CYCLE_DECAY = 0.7
IMPEDANCE_WINDOW_S = 1.0  # the eq. 7 tracking error is taken over this after release [s]
# a controller's metric must be at most (1 - margin) x open loop's: overshoot and settling 20 %
# lower, residual vibration half (issue 10's rule); the absolute floors keep a plant that open
# loop already handles (e.g. hardly any overshoot) from demanding a tenth of a degree
BEAT_MARGINS = {"overshoot_deg": 0.2, "residual_deg": 0.5, "settling_s": 0.2}
BEAT_FLOORS = {"overshoot_deg": 0.5, "residual_deg": 0.5, "settling_s": 0.1}


def _last_exceed_time(t: np.ndarray, e: np.ndarray, band: float) -> float | None:
    outside = np.flatnonzero(np.abs(e) > band)
    if outside.size == 0:
        return 0.0
    if outside[-1] == e.size - 1:
        return None  # still outside at the end: it never settled within the record
    return float(t[outside[-1]] - t[0])


def deactuation_metrics(
    t_s: np.ndarray,
    angle_rad: np.ndarray,
    release_index: int = 0,
    reference_rad: np.ndarray | float = 0.0,
) -> dict[str, Any]:
    """Metrics of the response from ``release_index`` on (see the module docstring)."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(angle_rad, dtype=float)
    ref = np.broadcast_to(np.asarray(reference_rad, dtype=float), y.shape)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError(f"t_s and angle_rad must be 1-D of one length; got {t.shape}, {y.shape}")
    if not 0 <= release_index < t.size - 1:
        raise ValueError(f"release_index = {release_index}; allowed: 0..{t.size - 2}")
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(t))):
        raise ValueError("angle_rad and t_s must be finite")
    t, e = t[release_index:], (y - ref)[release_index:]
    e0 = float(e[0])
    sign = 1.0 if e0 >= 0 else -1.0
    es = sign * e * RAD2DEG  # positive on the release side
    crossed = np.flatnonzero(es < 0)
    overshoot = float(max(0.0, -es.min()))
    residual = 0.0
    if crossed.size:
        after = es[crossed[0] :]
        residual = float(after.max() - after.min())
    counts, _ = np.histogram(es, bins=HISTOGRAM_EDGES_DEG)
    settling = _last_exceed_time(t, es, 0.02 * abs(e0) * RAD2DEG)
    return {
        "release_angle_deg": float(e0 * RAD2DEG),
        "swing_deg": float(es.max() - es.min()),
        "overshoot_deg": overshoot,
        "residual_vibration_deg": residual,
        "settled": settling is not None,
        "settling_time_s": settling,
        "settling_time_1deg_s": _last_exceed_time(t, es, 1.0),
        "iae_deg_s": float(np.trapezoid(np.abs(es), t)),
        "share_below_zero": float(np.mean(es < 0)),
        "histogram_counts": [int(c) for c in counts],
    }


def _cell(value: object) -> str:
    return "never" if value is None else f"{float(value):.3f}"  # type: ignore[arg-type]


def format_metrics_table(rows: dict[str, dict[str, Any]]) -> str:
    """A plain-text table: one row per run, one column per metric."""
    heads = ["run", *METRIC_NAMES]
    table = [heads]
    for name, mt in rows.items():
        table.append([name] + [_cell(mt[k]) for k in METRIC_NAMES])
    widths = [max(len(r[i]) for r in table) for i in range(len(heads))]
    lines = [
        "  ".join(
            c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))
        )
        for r in table
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def limit_cycle_metrics(
    t_s: np.ndarray,
    angle_rad: np.ndarray,
    valve_state: np.ndarray | None = None,
    window_s: float = LIMIT_CYCLE_WINDOW_S,
) -> dict[str, Any]:
    """Peak-to-peak angle [deg] and valve switches per second [1/s] over the last ``window_s``
    [s] of the record, and the verdict ``limit_cycle`` (either above its threshold).

    ``valve_state`` (T, n_valves): one switch is one valve changing state between two samples;
    None counts no switches. The window holds the samples with t >= t_end - window_s; the
    window before it is as long (``previous_p2p_deg``).
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(angle_rad, dtype=float)
    if t.shape != y.shape or t.ndim != 1 or t.size < 2:
        raise ValueError(
            f"t_s and angle_rad must be 1-D of one length >= 2; got {t.shape}, {y.shape}"
        )
    if not (math.isfinite(window_s) and 0.0 < window_s <= t[-1] - t[0]):
        raise ValueError(f"window_s = {window_s!r} s; allowed: (0, {float(t[-1] - t[0])!r}] s")
    eps = 1e-9 * max(1.0, abs(t[-1]))
    sel = np.flatnonzero(t >= t[-1] - window_s - eps)
    p2p = float((y[sel].max() - y[sel].min()) * RAD2DEG)
    before = np.flatnonzero((t >= t[-1] - 2 * window_s - eps) & (t < t[sel[0]]))
    p2p_before = float((y[before].max() - y[before].min()) * RAD2DEG) if before.size else p2p
    switches = 0
    if valve_state is not None:
        v = np.asarray(valve_state)
        if v.shape[0] != t.size:
            raise ValueError(
                f"valve_state has {v.shape[0]} rows; allowed: {t.size} (one per sample)"
            )
        switches = int(np.count_nonzero(np.diff(v[sel].astype(int), axis=0)))
    rate = switches / window_s
    sustained = p2p > LIMIT_CYCLE_P2P_DEG and p2p >= LIMIT_CYCLE_DECAY * p2p_before
    return {
        "window_s": float(window_s),
        "last_p2p_deg": p2p,
        "previous_p2p_deg": p2p_before,
        "last_switches_per_s": float(rate),
        "limit_cycle": bool(sustained or rate > LIMIT_CYCLE_SWITCHES_PER_S),
    }


def impedance_tracking_rms_deg(
    dt: float,
    angle_rad: np.ndarray,
    release_index: int,
    m: float,
    b: float,
    k_bar: float,
    window_s: float = IMPEDANCE_WINDOW_S,
    reference_rad: float = 0.0,
) -> float:
    """RMS [deg] of the angle minus the target impedance's free response (eq. 7, sample time
    ``dt`` [s], released at rest from the angle at ``release_index`` toward ``reference_rad``)
    over samples k0 .. k0 + round(window_s / dt)."""
    from controllers.impedance import ImpedanceSpec

    y = np.asarray(angle_rad, dtype=float)
    n = round(window_s / dt)
    k0 = int(release_index)
    if n < 1 or not 0 <= k0 <= y.size - n - 1:
        raise ValueError(
            f"window_s = {window_s!r} s from sample {k0}; allowed: at least one period and"
            f" inside the {y.size} samples"
        )
    target = ImpedanceSpec(m=m, b=b, k_bar=k_bar).discretize(dt)
    ref = target.theta_free_response(float(y[k0]), n, reference_rad)
    return float(np.sqrt(np.mean((y[k0 : k0 + n + 1] - ref) ** 2)) * RAD2DEG)


def beats_open_loop(row: dict[str, float], open_row: dict[str, float]) -> dict[str, bool]:
    """Per metric (overshoot_deg, residual_deg, settling_s): does ``row`` beat open loop's on the
    same plant with the margin, ``row <= max((1 - margin) open, floor)`` (``BEAT_MARGINS``,
    ``BEAT_FLOORS``)?"""
    return {
        k: row[k] <= max((1.0 - BEAT_MARGINS[k]) * open_row[k], BEAT_FLOORS[k])
        for k in BEAT_MARGINS
    }


def closed_loop_metrics(run: Any) -> dict[str, Any]:
    """``deactuation_metrics`` of a ``RunRecord``'s signed angle plus the limit-cycle detector
    (after the release; None when less than two windows of it were recorded) and, for an
    impedance controller (``run.meta["controller"] == "smc"`` with m, b, k_bar in
    ``run.meta["controller_params"]``), ``impedance_tracking_rms_deg`` (else None). The angle
    is the one the run recorded (the sensor's); ``twin robustness`` uses the true angle."""
    mt = deactuation_metrics(run.t_s, run.signed_angle_rad, run.release_index)
    k0 = run.release_index
    after = float(run.t_s[-1] - run.t_s[k0])
    mt["limit_cycle"] = None  # a record too short after the release to tell
    if after >= 2 * LIMIT_CYCLE_WINDOW_S:
        mt["limit_cycle"] = limit_cycle_metrics(
            run.t_s[k0:], run.signed_angle_rad[k0:], run.valve_state[k0:]
        )
    mt["impedance_tracking_rms_deg"] = None
    meta = run.meta
    p = meta.get("controller_params") or {}
    n = round(IMPEDANCE_WINDOW_S / run.dt)
    if meta.get("controller") == "smc" and {"m", "b", "k_bar"} <= set(p):
        if run.release_index + n < len(run.t_s):
            mt["impedance_tracking_rms_deg"] = impedance_tracking_rms_deg(
                run.dt, run.signed_angle_rad, run.release_index, p["m"], p["b"], p["k_bar"]
            )
    return mt
