"""Figure of the reachable impedances (``twin.experiments.reachable``): per target mass m, the
smallest eq. 7 tracking RMS any command within the supply gives on the identified model, over
damping b and stiffness k_bar, with the 1 deg boundary and figure 7's grid marked."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

FIG7_B = (10, 15, 20, 25, 30)  # figure 7's b grid (m = 1, k_bar = 500)
FIG7_M = (0.5, 1, 2, 3, 4)  # its m grid (b = 20, k_bar = 500)
FIG7_K = (250, 500, 750, 1000)  # its k_bar grid (m = 1, b = 20)


def write_reachable_figure(path: Path, grid: dict[str, Any], title: str) -> Path:
    """One panel per m of ``grid`` (``reachable_grid``'s result): best RMS [deg] over b [1/s]
    and k_bar [1/s^2] (log scale), the 1 deg contour, figure 7's points; PNG at ``path``."""
    ms, bs, ks = grid["m"], np.asarray(grid["b"]), np.asarray(grid["k_bar"])
    rms = np.asarray(grid["rms_deg"])
    fig, axes = plt.subplots(1, len(ms), figsize=(4.2 * len(ms), 4.2), squeeze=False)
    vmax = max(3.0, float(np.nanmax(rms)))
    for ax, m, panel in zip(axes[0], ms, rms, strict=True):
        mesh = ax.pcolormesh(bs, ks, panel.T, shading="nearest", cmap="magma_r", vmin=0,
                             vmax=vmax)  # fmt: skip
        if np.nanmin(panel) < 1.0 < np.nanmax(panel):
            ax.contour(bs, ks, panel.T, levels=[1.0], colors="cyan", linewidths=2)
        pts = [(b, 500) for b in FIG7_B] if m == 1 else []
        pts += [(20, k) for k in FIG7_K] if m == 1 else []
        pts += [(20, 500)] if m in FIG7_M else []
        if pts:
            x, y = zip(*pts, strict=True)
            ax.plot(x, y, "o", mfc="none", mec="tab:green", ms=8, label="figure 7 grid")
            ax.legend(loc="upper right", fontsize=8)
        ax.set_yscale("log")
        ax.set_xlabel("b [1/s]")
        ax.set_ylabel("k_bar [1/s^2]")
        ax.set_title(f"m = {m:g}: best eq. 7 RMS [deg]")
        fig.colorbar(mesh, ax=ax, fraction=0.046)
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
