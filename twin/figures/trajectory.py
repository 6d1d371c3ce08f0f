"""The trajectory figure (the paper's figure 9): the plate centre's path in 3D and from above."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from twin.experiments.runlog import RunRecord
from twin.plant import plate_normals


def _chamber_marks(top, run: RunRecord, tip: np.ndarray) -> None:
    """Where each chamber sits (azimuth 60 deg * i) on the top view, outside the path."""
    az = run.meta.get("geometry", {}).get("chamber_azimuth_rad") or [
        i * math.pi / 3 for i in range(6)
    ]
    r = 1.15 * max(float(np.max(np.abs(tip[:, :2]))), 1.0)
    for i, a in enumerate(az):
        x, y = r * math.cos(a), r * math.sin(a)
        top.plot([0, x], [0, y], color="0.8", lw=0.6, zorder=0)
        top.text(x, y, f"ch {i}", fontsize=8, color="0.3", ha="center", va="center",
                 bbox={"boxstyle": "round", "fc": "white", "ec": "0.7", "lw": 0.5})  # fmt: skip


def tip_path_png(path: Path, runs: dict[str, RunRecord]) -> Path:
    """The plate centre's path for each run (the paper's figure 9): 3D on top, the top view of
    the releases below; the motion after each release (the vibration) in red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(runs)
    fig = plt.figure(figsize=(5.5 * n, 9))
    for i, (name, run) in enumerate(runs.items()):
        if run.body_pos is not None:
            tip = run.body_pos[:, -1, :] * 1e3
        else:  # rig: a pointer of the body's length along the plate normal
            tip = plate_normals(run.angle_rad, run.direction_rad) * 100
        releases = [ph["release_index"] for ph in run.meta["phases"]]
        ends = [ph["end_index"] + 1 for ph in run.meta["phases"]]
        ax = fig.add_subplot(2, n, i + 1, projection="3d")
        ax.plot(tip[:, 0], tip[:, 1], tip[:, 2], lw=0.7, color="C0")
        top = fig.add_subplot(2, n, n + i + 1)
        notes = []
        for ph, i0, i1 in zip(run.meta["phases"], releases, ends, strict=True):
            seg = tip[i0:i1]
            ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], lw=1.2, color="C3")
            top.plot(seg[:, 0], seg[:, 1], lw=1.0, color="C3")
            top.scatter(*seg[0, :2], s=14, color="k", zorder=3)
            off = ph.get("off_plane")
            text = f"release of chamber {ph['chamber']}"
            if off:  # the largest excursion across the released chamber's bending plane
                mm = off["off_plane_mm"]
                text = f"ch {ph['chamber']}: off-plane {off['off_plane_deg']:+.2f} deg"
                text += "" if mm != mm else f" / {mm:+.1f} mm"
            # a short tag beside the release point, across its path (the chamber marks sit
            # outside the path); the sentences in a legend below the axes: nothing overlaps
            x0, y0 = seg[0, :2]
            norm = math.hypot(x0, y0) or 1.0
            top.annotate(str(ph["chamber"]), (x0, y0), fontsize=8, fontweight="bold",
                         xytext=(-9 * y0 / norm, 9 * x0 / norm), textcoords="offset points",
                         ha="center", va="center")  # fmt: skip
            notes.append(text)
        _chamber_marks(top, run, tip)
        handles = [top.plot([], [], " ", label=t)[0] for t in notes]
        top.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16),
                   frameon=False, handlelength=0, title="release (tag: chamber)",
                   title_fontsize=7)  # fmt: skip
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_zlabel("z [mm]")
        top.set_aspect("equal", adjustable="datalim")  # an in-plane path has no y extent
        top.grid(alpha=0.3)
        top.set_xlabel("x [mm]")
        top.set_ylabel("y [mm]")
        over = ", ".join(f"{ph['metrics']['overshoot_deg']:.1f}" for ph in run.meta["phases"])
        ax.set_title(f"{name}\ntip path; red: after each release", fontsize=9)
        top.set_title(f"top view (ch i: chamber i's side), off-plane max per release\n"
                      f"overshoot [deg]: {over}", fontsize=8)  # fmt: skip
    first = next(iter(runs.values()))
    seq = [ph["chamber"] for ph in first.meta["phases"]]
    k = max(int(first.meta["phases"][0]["release_index"]) - 1, 0)
    p_kpa = float(first.pressure_pa[k, seq[0]]) / 1e3
    fig.suptitle(
        f"figure 9: chambers {', '.join(map(str, seq))} held at {p_kpa:.0f} kPa and released in"
        " turn; inflating chamber i bends the body away from its side"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
