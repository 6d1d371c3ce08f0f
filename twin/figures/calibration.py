"""The calibration figure: measured vs calibrated vs nominal twin on the validation cycles, and the
parameter table (value, std, robust std, 95 % interval, initial, whether the data determine it).
With several logs or an off-plane channel (a per-chamber calibration): each chamber's bend seen
from above (tip tilt vector: its direction and its off-plane part, measured vs calibrated) and
the off-plane bend over time."""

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
        iv = p.get("interval_95")
        ivs = "-" if not iv else f"{iv[0]:.4g} .. {iv[1]:.4g}"
        rows.append([key, _num(p["initial"]), _num(p["value"]), _num(std) + rel,
                     _num(p.get("std_robust")), ivs,
                     "yes" if p["determined"] else "NO"])  # fmt: skip
    return rows


def _chamber_panels(fig, grid, result: CalibrationResult) -> None:
    """Top view of each log's tip tilt (measured vs calibrated) and its off-plane bend."""
    from twin.plant import CHAMBER_SPACING_RAD

    top = fig.add_subplot(grid[0])
    off = fig.add_subplot(grid[1])
    for k, p in enumerate(result.per_log):
        if "perp_measured" not in p:
            continue
        away = p["chamber"] * CHAMBER_SPACING_RAD + math.pi
        ca, sa = math.cos(away), math.sin(away)
        for kind, style in (("measured", {"color": "k", "lw": 0.8}),
                            ("calibrated", {"color": f"C{k}", "lw": 1.4})):  # fmt: skip
            a, q = p[kind] / DEG, p[f"perp_{kind}"] / DEG
            top.plot(a * ca - q * sa, a * sa + q * ca, **style,
                     label=f"chamber {p['chamber']}" if kind == "calibrated" else None)  # fmt: skip
        t = np.asarray(p["t"])
        off.plot(t, p["perp_measured"] / DEG, color="k", lw=0.6)
        off.plot(t, p["perp_calibrated"] / DEG, color=f"C{k}", lw=1.2,
                 label=f"chamber {p['chamber']} (black: measured)")  # fmt: skip
    top.set_aspect("equal", adjustable="datalim")
    top.set_xlabel("tilt x [deg]")
    top.set_ylabel("tilt y [deg]")
    top.set_title("bend direction from above: measured (black) vs calibrated", fontsize=9)
    top.grid(alpha=0.3)
    top.legend(fontsize=7, loc="best")
    off.set_xlabel("time [s]")
    off.set_ylabel("off-plane bend [deg]")
    off.set_title("off-plane motion (perpendicular to each chamber's plane)", fontsize=9)
    off.grid(alpha=0.3)
    off.legend(fontsize=7, loc="upper right")


def write_calibration_figure(path: str | Path, result: CalibrationResult) -> Path:
    """Validation traces [deg] over time [s] and the parameter table, as one PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = parameter_rows(result)
    chambers = any("perp_measured" in p for p in result.per_log) and (
        len(result.per_log) > 1 or any("[" in k for k in result.values)
    )
    n_rows = 3 if chambers else 2
    ratios = [3, 3, 1 + 0.25 * len(rows)] if chambers else [3, 1 + 0.25 * len(rows)]
    fig = plt.figure(figsize=(12, 6.5 + 0.25 * len(rows) + (4 if chambers else 0)))
    grid = fig.add_gridspec(n_rows, 2, height_ratios=ratios)
    ax = fig.add_subplot(grid[0, :])
    axt = fig.add_subplot(grid[-1, :])
    if chambers:
        _chamber_panels(fig, [grid[1, 0], grid[1, 1]], result)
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
        cellText=rows, colLabels=["parameter (SI)", "initial", "value", "std (local)",
                                  "std (robust)", "95 % interval", "determined"],
        loc="center", cellLoc="left", colLoc="left",
        colWidths=[0.3, 0.09, 0.09, 0.14, 0.09, 0.19, 0.1],
    )  # fmt: skip
    table.auto_set_font_size(False)
    table.set_fontsize(9)
    table.scale(1.0, 1.3)
    for (r, _c), cell in table.get_celld().items():
        if r > 0 and rows[r - 1][-1] == "NO":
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
