"""Deactuation figures (the paper's figures 7 and 8): responses over time and angle histograms."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from twin.experiments.metrics import HISTOGRAM_EDGES_DEG
from twin.experiments.runlog import RunRecord

DEG = math.pi / 180.0


def write_figure(
    path: Path, runs: dict[str, RunRecord], metrics: dict[str, dict[str, Any]], title: str
) -> Path:
    """Responses [deg] over time after release and their angle histograms (figure 8 style)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, axh) = plt.subplots(1, 2, figsize=(12, 4.5), gridspec_kw={"width_ratios": [2, 1]})
    centers = 0.5 * (HISTOGRAM_EDGES_DEG[1:] + HISTOGRAM_EDGES_DEG[:-1])
    width = 1.0 / (len(runs) + 1)
    for i, (name, r) in enumerate(runs.items()):
        k0 = r.release_index
        t = r.t_s[k0:] - r.t_s[k0]
        (line,) = ax.plot(t, r.signed_angle_rad[k0:] / DEG, label=name)
        ref = getattr(r, "impedance_reference_rad", None)
        if ref is not None:
            ax.plot(t, ref[k0:] / DEG, ls=":", color=line.get_color(), lw=1)
        axh.bar(
            centers - 0.5 + (i + 0.5) * width,
            metrics[name]["histogram_counts"],
            width,
            color=line.get_color(),
            label=name,
        )
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("time after release [s] (dotted: impedance target of the SMC runs)")
    ax.set_ylabel("bending angle [deg]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    axh.set_xlabel("angle [deg] (1 deg bins)")
    axh.set_ylabel("samples")
    axh.set_xlim(-10, 10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
