"""The numbers behind MATLAB's ``compare`` and ``resid`` plots, for a model on validation data.

Plain arrays (SI) so that ``twin.figures`` can draw them without depending on this package.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.arx_model import ArxModel
from twin.ident.data import IdentData
from twin.ident.simulate import fit_percent, predict, simulate
from twin.ident.validate import whiteness


def step_response(model: ArxModel, samples: int) -> np.ndarray:
    """Deviation output [y_unit] of ``model`` to a unit step of v at k = 0 from rest."""
    y = np.zeros(samples)
    for k in range(samples - 1):
        acc = sum(a * y[k - i] for i, a in enumerate(model.A) if k - i >= 0)
        acc += sum(b for j, b in enumerate(model.B) if k - model.delay - j >= 0)
        y[k + 1] = acc
    return y


def model_diagnostics(model: ArxModel, val: IdentData, step_s: float = 2.0) -> dict[str, Any]:
    """Free-run output and fit % on ``val``, one-step residual autocorrelation with its 99 %
    band, the step response over ``step_s`` [s] and the poles."""
    y_free = simulate(model, val.u, val.y)
    ok = np.isfinite(y_free)
    y1 = predict(model, val.u, val.y, 1)
    e = (val.y - y1)[np.isfinite(y1)]
    w = whiteness(e) if e.size > 2 else {"acf": [], "band": 0.0}
    ns = max(50, round(step_s / model.dt))
    return {
        "t_s": val.t - val.t[0],
        "y_measured": val.y,
        "y_free_run": y_free,
        "fit_free_run_pct": fit_percent(val.y[ok], y_free[ok]) if ok.any() else float("nan"),
        "residual_acf": np.asarray(w["acf"], dtype=float),
        "residual_band": float(w["band"]),
        "residual_samples": int(e.size),
        "step_t_s": np.arange(ns) * model.dt,
        "step_response": step_response(model, ns),
        "dc_gain": model.dc_gain(),
        "poles": model.poles(),
        "stable": model.is_stable(),
    }
