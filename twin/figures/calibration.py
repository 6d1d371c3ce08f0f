"""The calibration figure: measured vs calibrated vs nominal twin on the validation cycles, and the
parameter table (value, std, initial, whether the data determine it)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from twin.calibration import CalibrationResult

DEG = math.pi / 180.0


def _num(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.4g}"


def parameter_rows(result: CalibrationResult) -> list[list[str]]:
    """Rows (key, unit-free SI numbers) of the table: key, initial, value, std, determined."""
    rows = []
    for key, p in result.parameters().items():
        std = p["std"]
        rel = f" ({100 * std / abs(p['value']):.2g} %)" if std and p["value"] else ""
        rows.append([key, _num(p["initial"]), _num(p["value"]), _num(std) + rel,
                     "yes" if p["determined"] else "NO"])  # fmt: skip
    return rows


def write_calibration_figure(path: str | Path, result: CalibrationResult) -> Path:
    """Validation traces [deg] over time [s] and the parameter table, as one PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = parameter_rows(result)
    fig, (ax, axt) = plt.subplots(
        2, 1, figsize=(11, 6.5 + 0.25 * len(rows)),
        gridspec_kw={"height_ratios": [3, 1 + 0.25 * len(rows)]},
    )  # fmt: skip
    val = slice(result.split_index, None)
    t = np.asarray(result.t)[val]
    cal, nom = result.fit_free_run_val_pct, result.fit_nominal_val_pct
    # the calibrated twin wide and light underneath, the measurement narrow on top: where they
    # coincide (a good fit) both stay visible
    ax.plot(
        t,
        result.calibrated_rad[val] / DEG,
        color="C0",
        lw=3.2,
        alpha=0.55,
        zorder=2,
        label=f"calibrated twin, free run: fit {cal:.1f} %",
    )
    ax.plot(t, result.measured_rad[val] / DEG, color="k", lw=0.9, zorder=3,
            marker=".", ms=2.5, markevery=5, label="measured (log)")  # fmt: skip
    ax.plot(t, result.nominal_rad[val] / DEG, color="C3", lw=1.0, ls="--",
            label=f"nominal twin (start), free run: fit {nom:.1f} %")  # fmt: skip
    ax.set_xlabel("time [s]")
    ax.set_ylabel("bending angle [deg]")
    ax.set_title(f"Calibration on {result.log_name} ({result.mode} replay): held-out cycles")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=9)
    axt.axis("off")
    table = axt.table(
        cellText=rows, colLabels=["parameter (SI)", "initial", "value", "std", "determined"],
        loc="center", cellLoc="left", colLoc="left", colWidths=[0.42, 0.13, 0.13, 0.2, 0.12],
    )  # fmt: skip
    table.auto_set_font_size(False)
    table.set_fontsize(9)
    table.scale(1.0, 1.3)
    for (r, _c), cell in table.get_celld().items():
        if r > 0 and rows[r - 1][4] == "NO":
            cell.set_facecolor("#fde2e2")
    if result.warnings:  # wrapped to the figure's width, every warning whole
        import textwrap

        text = "\n".join(textwrap.fill(w, 150) for w in result.warnings)
        fig.text(0.01, 0.005, text, fontsize=7, color="C3", ha="left", va="bottom", wrap=True)
        n_lines = text.count("\n") + 1
        fig.set_figheight(fig.get_figheight() + 0.14 * n_lines)
        fig.tight_layout(rect=(0, 0.14 * n_lines / fig.get_figheight() + 0.01, 1, 1))
    else:
        fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
