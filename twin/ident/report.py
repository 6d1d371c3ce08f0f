"""Reports of an order search: a text table for people, a JSON-able dict, and the model's meta."""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
from typing import Any

import numpy as np

from controllers.arx_model import ArxModel
from twin.ident.data import IdentData
from twin.ident.select import Selection

REPORT_FORMAT = "softtwin-identification"
REPORT_VERSION = 1


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy types converted and non-finite floats replaced by None (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _pct(x: float | None) -> str:
    if x is None:
        return "-"
    if not math.isfinite(x) or x < -999:
        return "<-999"
    return f"{x:7.2f}"


def format_table(selection: Selection, y_unit: str = "rad", u_unit: str = "Pa") -> str:
    """One line per candidate; fit % labelled one-step (1st) and free-run (free)."""
    head = (
        f"{'':1}{'n':>2} {'m':>2} {'nk':>2} {'1st est':>7} {'free est':>8} {'1st val':>7}"
        f" {'free val':>8} {'FPE':>9} {'AIC':>10} {'cond':>8} {'white':>5} {'|p|max':>6}"
        f" {'stable':>6}  B0 +- 1 sigma [{y_unit}/{u_unit}] (|B0|>3 sigma)"
    )
    lines = [head, "-" * len(head)]
    for r in selection.candidates:
        mark = "*" if r.get("selected") else " "
        if "error" in r:
            lines.append(f"{mark}{r['n']:>2} {r['m']:>2}  error: {r['error']}")
            continue
        w = r["whiteness"]
        lines.append(
            f"{mark}{r['n']:>2} {r['m']:>2} {r['matlab_orders'][2]:>2}"
            f" {_pct(r['fit_one_step_est_pct']):>7} {_pct(r['fit_free_run_est_pct']):>8}"
            f" {_pct(r['fit_one_step_val_pct']):>7} {_pct(r['fit_free_run_val_pct']):>8}"
            f" {r['fpe']:9.3g} {r['aic']:10.4g} {r['condition']:8.3g}"
            f" {'yes' if w['white'] else 'no':>5} {r['max_pole_abs']:6.3f}"
            f" {'yes' if r['stable'] else 'NO':>6}  {r['B0']:.4g} +- {r['B0_std']:.2g}"
            f" ({'significant' if r['B0_significant'] else 'not significant'})"
        )
    best = selection.best_row
    lines.append(
        f"selected: n={best['n']} m={best['m']} delay={best['delay']} ({best['method']});"
        f" {selection.rule}"
    )
    lines.append(
        "fit % = 100 (1 - |y - yhat| / |y - mean y|); 1st: one-step prediction, free: free-run"
        " simulation; white: residual autocorrelation at lags 1..25 inside 2.58/sqrt(N)"
    )
    for w in selection.warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def _summary(row: dict[str, Any]) -> dict[str, Any]:
    keys = (
        "n",
        "m",
        "delay",
        "matlab_orders",
        "method",
        "n_rows",
        "fit_one_step_est_pct",
        "fit_free_run_est_pct",
        "fit_one_step_val_pct",
        "fit_free_run_val_pct",
        "mse",
        "fpe",
        "aic",
        "condition",
        "max_pole_abs",
        "stable",
        "B0",
        "B0_std",
        "B0_significant",
    )
    out = {k: row.get(k) for k in keys}
    w = row.get("whiteness") or {}
    out["whiteness"] = {
        k: w.get(k) for k in ("white", "band", "max_abs", "lags_outside", "ljung_box_p")
    }
    return out


def _data_summary(d: IdentData | None) -> dict[str, Any] | None:
    if d is None:
        return None
    return {
        "samples": len(d),
        "t0_s": float(d.t[0]) if len(d) else None,
        "t1_s": float(d.t[-1]) if len(d) else None,
        "cycles": int(d.cycle_starts.size),
        "segment": d.source.get("segment"),
    }


def identification_dict(
    selection: Selection,
    est: IdentData,
    val: IdentData | None,
    provenance: dict[str, Any] | None = None,
    model: ArxModel | None = None,
) -> dict[str, Any]:
    """The whole search as a JSON-able dict: data, every candidate, the choice and its model
    (``model`` defaults to :func:`selected_model`)."""
    if model is None:
        model = selected_model(selection, est, val, provenance)
    return jsonable(
        {
            "format": REPORT_FORMAT,
            "version": REPORT_VERSION,
            "created_utc": _now(),
            "provenance": provenance or {},
            "data": {
                "dt_s": est.dt,
                "source": est.source,
                "estimation": _data_summary(est),
                "validation": _data_summary(val),
            },
            "selection": {
                "rule": selection.rule,
                "score": selection.score_key,
                "index": selection.index,
                "warnings": [*selection.warnings, *_fit_warnings(selection.best)],
            },
            "selected": selection.best_row,
            "candidates": selection.candidates,
            "model": model.to_dict(),
        }
    )


def _fit_warnings(fit: Any) -> list[str]:
    w = fit.info.get("warning")
    return [w] if w else []


def selected_model(
    selection: Selection,
    est: IdentData,
    val: IdentData | None,
    provenance: dict[str, Any] | None = None,
) -> ArxModel:
    """The chosen model with its fit report and provenance in ``meta``."""
    fit = selection.best
    meta = {
        "identification": jsonable(
            {
                "tool": "twin.ident",
                "created_utc": _now(),
                "report": _summary(selection.best_row),
                "selection_rule": selection.rule,
                "warnings": [*selection.warnings, *_fit_warnings(fit)],
                "candidates": len(selection.candidates),
                "estimation": _data_summary(est),
                "validation": _data_summary(val),
                "source": est.source,
                "instruments": fit.info.get("instruments"),
                "provenance": provenance or {},
            }
        )
    }
    return dataclasses.replace(fit.model, meta=meta)


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
