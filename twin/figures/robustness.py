"""Figure of the robustness study: per controller, the distribution of each metric over the draws
(box plot with every draw as a dot), and the true-angle responses of every draw."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

PANELS = (
    ("overshoot_deg", "overshoot [deg]"),
    ("residual_deg", "residual vibration [deg]"),
    ("settling_s", "2 % settling time [s]"),
)


def write_robustness_figure(
    path: Path,
    rows: list[dict[str, Any]],
    labels: list[str],
    traces: dict[int, dict[str, np.ndarray]],
    t_s: np.ndarray,
    title: str,
) -> Path:
    """Box and strip plots of overshoot, residual and settling per controller, and the
    responses [deg] over time [s] per controller; written to ``path`` (PNG)."""
    fig, axes = plt.subplots(2, 3, figsize=(14, 8))
    rng = np.random.default_rng(0)  # horizontal jitter of the dots only
    for ax, (key, name) in zip(axes[0], PANELS, strict=True):
        data = [[r[key] for r in rows if r["controller"] == c] for c in labels]
        ax.boxplot(data, showfliers=False)
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=20)
        for i, d in enumerate(data, start=1):
            ax.plot(i + rng.uniform(-0.15, 0.15, len(d)), d, ".", alpha=0.5, ms=4)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    shown = [*[c for c in labels if c != "open"][:2], "open"]
    for ax, label in zip(axes[1], shown, strict=False):
        for tr in traces.values():
            ax.plot(t_s, tr[label], lw=0.6, alpha=0.5)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_title(f"{label}: true angle, every draw")
        ax.set_xlabel("time after release [s]")
        ax.set_ylabel("angle [deg]")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
