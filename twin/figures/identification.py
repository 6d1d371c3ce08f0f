"""``identify.png``: what MATLAB's ``compare`` and ``resid`` show for the selected ARX model.

Four panels from :func:`twin.ident.diagnostics.model_diagnostics` (SI arrays): measured vs
free-run model output on the validation cycles with the fit %, autocorrelation of the one-step
residuals with the 99 % band 2.58/sqrt(N), the step response per kPa, the poles in the unit circle.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

DEG = math.pi / 180.0


def identify_png(path: Path, d: dict[str, Any], title: str) -> Path:
    """Write the four-panel figure of the diagnostics ``d`` (y in rad, input in Pa)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    ax_c, ax_r, ax_s, ax_p = axes.ravel()
    ax_c.plot(d["t_s"], d["y_measured"] / DEG, color="k", lw=1.6, label="measured")
    ax_c.plot(
        d["t_s"], d["y_free_run"] / DEG, color="tab:red", ls="--", lw=1.2,
        label=f"model, free run (fit {d['fit_free_run_pct']:.1f}%)",
    )  # fmt: skip
    ax_c.set(xlabel="time in the validation data [s]", ylabel="bending angle [deg]")
    ax_c.set_title("measured vs model on the validation cycles (compare)")
    ax_c.legend(loc="best", fontsize=8)

    acf = d["residual_acf"]
    band = d["residual_band"]
    lags = np.arange(1, acf.size + 1)
    ax_r.axhspan(-band, band, color="tab:blue", alpha=0.15, label=f"99% band (±{band:.3f})")
    ax_r.vlines(lags, 0.0, acf, color="k", lw=1.2)
    ax_r.plot(lags, acf, "o", color="k", ms=4, label="autocorrelation")
    ax_r.axhline(0.0, color="k", lw=0.5)
    ax_r.set(xlabel="lag [samples]", ylabel="normalised autocorrelation [-]")
    ax_r.set_title(f"one-step residuals on validation (resid), N = {d['residual_samples']}")
    ax_r.legend(loc="upper right", fontsize=8)

    per_kpa = 1e3 / DEG
    ax_s.step(d["step_t_s"], d["step_response"] * per_kpa, where="post", color="tab:green")
    ax_s.set(xlabel="time [s]", ylabel="angle [deg] for a 1 kPa input step")
    ax_s.set_title(f"step response (DC gain {d['dc_gain'] * per_kpa:.3g} deg/kPa)")
    ax_s.grid(alpha=0.3)

    th = np.linspace(0, 2 * np.pi, 400)
    p = np.asarray(d["poles"])
    ax_p.plot(np.cos(th), np.sin(th), color="0.5", lw=0.8, label="unit circle")
    ax_p.plot(p.real, p.imag, "x", color="tab:red", ms=9, mew=2, label="poles")
    lim = max(1.15, float(np.max(np.abs(p))) * 1.1)
    ax_p.set(xlim=(-lim, lim), ylim=(-lim, lim), xlabel="Re z", ylabel="Im z", aspect="equal")
    state = "stable" if d["stable"] else "UNSTABLE"
    ax_p.set_title(f"poles: max |p| = {float(np.max(np.abs(p))):.3f} ({state})")
    ax_p.legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
