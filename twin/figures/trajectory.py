"""The trajectory figure (the paper's figure 9): the plate centre's path in 3D and from above."""

from __future__ import annotations

from pathlib import Path

from twin.experiments.runlog import RunRecord
from twin.plant import plate_normals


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
        for ph, i0, i1 in zip(run.meta["phases"], releases, ends, strict=True):
            seg = tip[i0:i1]
            ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], lw=1.2, color="C3")
            top.plot(seg[:, 0], seg[:, 1], lw=1.0, color="C3")
            top.scatter(*seg[0, :2], s=12, color="k")
            off = ph.get("off_plane")
            if off:  # the largest excursion across the released chamber's bending plane
                mm = off["off_plane_mm"]
                text = f"ch {ph['chamber']}: {off['off_plane_deg']:+.2f} deg"
                text += "" if mm != mm else f" / {mm:+.1f} mm"
                right = seg[0, 0] > 0  # keep the label inside the axes
                top.annotate(text, seg[0, :2], fontsize=7, xytext=(-4 if right else 4, 4),
                             textcoords="offset points",
                             ha="right" if right else "left")  # fmt: skip
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_zlabel("z [mm]")
        top.set_aspect("equal", adjustable="datalim")  # an in-plane path has no y extent
        top.grid(alpha=0.3)
        top.set_xlabel("x [mm]")
        top.set_ylabel("y [mm]")
        over = ", ".join(f"{ph['metrics']['overshoot_deg']:.1f}" for ph in run.meta["phases"])
        ax.set_title(f"{name}\ntip path; red: after each release", fontsize=9)
        top.set_title(f"top view; off-plane max per release; overshoot [deg]: {over}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
