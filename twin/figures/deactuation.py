"""Deactuation figures (the paper's figures 7 and 8): responses over time and angle histograms.

Lines carry the paper's names ("SMC b=25", "PID (Ziegler-Nichols)") and differ in dash pattern
and marker as well as colour; the histograms are small multiples, one per run, on the paper's
[-10, 10] deg bins; the title names the chamber, the pressure at release and what was held fixed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from twin.experiments.metrics import HISTOGRAM_EDGES_DEG
from twin.experiments.runlog import RunRecord
from twin.figures.labels import display_label, run_styles

DEG = math.pi / 180.0


def run_facts(runs: dict[str, RunRecord]) -> str:
    """'chamber 0, 33 kPa at release' (pressures listed if the runs differ)."""
    chambers = sorted({int(r.chamber) for r in runs.values()})
    pressures = []
    for r in runs.values():
        k = max(int(r.release_index) - 1, 0)
        pressures.append(float(r.pressure_pa[k, int(r.chamber)]) / 1e3)
    p = sorted({round(x) for x in pressures})
    ptext = f"{p[0]:g} kPa" if len(p) == 1 else "/".join(f"{x:g}" for x in p) + " kPa"
    return f"chamber {', '.join(map(str, chambers))}, {ptext} at release"


def fixed_params(runs: dict[str, RunRecord]) -> str:
    """The SMC impedance parameters all SMC runs share, e.g. 'SMC m=1, k=500'."""
    smc = [r.meta.get("controller_params", {}) for r in runs.values()]
    smc = [p for r, p in zip(runs.values(), smc, strict=True) if r.meta.get("controller") == "smc"]
    if not smc:
        return ""
    names = {"m": "m", "b": "b", "k_bar": "k"}
    same = [
        f"{names[k]}={smc[0][k]:g}" for k in names if all(p.get(k) == smc[0].get(k) for p in smc)
    ]
    return f"SMC {', '.join(same)}" if same else ""


def write_figure(
    path: Path, runs: dict[str, RunRecord], metrics: dict[str, dict[str, Any]], title: str
) -> Path:
    """Responses [deg] over time after release and one angle histogram per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(runs)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig = plt.figure(figsize=(13, 4.6 + 2.0 * rows))
    grid = fig.add_gridspec(1 + rows, cols, height_ratios=[2.4] + [1.0] * rows)
    ax = fig.add_subplot(grid[0, :])
    centers = 0.5 * (HISTOGRAM_EDGES_DEG[1:] + HISTOGRAM_EDGES_DEG[:-1])
    top = max(max(mt["histogram_counts"]) for mt in metrics.values()) or 1
    styles = run_styles(list(runs))
    for i, (name, r) in enumerate(runs.items()):
        k0 = r.release_index
        t = r.t_s[k0:] - r.t_s[k0]
        style = styles[name]
        ax.plot(t, r.signed_angle_rad[k0:] / DEG, label=display_label(name), ms=4, **style)
        ref = getattr(r, "impedance_reference_rad", None)
        if ref is not None:  # the only dotted lines of the figure
            ax.plot(t, ref[k0:] / DEG, ls=":", color=style["color"], lw=0.9, zorder=1)
        axh = fig.add_subplot(grid[1 + i // cols, i % cols])
        axh.bar(centers, metrics[name]["histogram_counts"], 1.0, color=style["color"],
                edgecolor="k", lw=0.4)  # fmt: skip
        axh.set(xlim=(-10, 10), ylim=(0, top * 1.05), xticks=np.arange(-10, 11, 5))
        axh.set_title(display_label(name), fontsize=9)
        if i % cols == 0:
            axh.set_ylabel("samples")
        if i // cols == rows - 1:
            axh.set_xlabel("angle [deg] (1 deg bins)")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("time after release [s] (dotted: impedance target of the SMC runs)")
    ax.set_ylabel("bending angle [deg]")
    facts = ", ".join(x for x in (run_facts(runs), fixed_params(runs)) if x)
    ax.set_title(f"{title}\n{facts}", fontsize=10)
    ax.legend(fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
