"""Judging an estimated model: fit %, FPE, AIC, conditioning, residual whiteness, poles, B_0.

A free-run fit of 96-99 % can hide badly wrong coefficients (see docs in /work/shared/notes), so the
evaluation always carries standard deviations, poles and residual tests next to the fit figures.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.special import chdtrc

from twin.ident._threads import single_blas_thread
from twin.ident.data import IdentData
from twin.ident.fit import FitResult
from twin.ident.simulate import fit_percent, model_start, predict, simulate

WHITENESS_LAGS = 25
BAND_Z99 = 2.58  # two-sided 99 % normal quantile
SIGNIFICANCE_SIGMAS = 3.0


def loss(residuals: np.ndarray) -> float:
    """Mean squared one-step residual V (maximum-likelihood noise variance) [y_unit^2]."""
    e = np.asarray(residuals, dtype=float)
    return float(e @ e) / e.size


def fpe(v: float, n_rows: int, n_params: int) -> float:
    """Akaike's final prediction error V (1 + d/N) / (1 - d/N) [y_unit^2], as MATLAB reports it."""
    return v * (1.0 + n_params / n_rows) / (1.0 - n_params / n_rows)


def aic(v: float, n_rows: int, n_params: int) -> float:
    """Raw AIC N log V + 2 d + N (log 2 pi + 1) (MATLAB's ``aic(sys)`` for a SISO model)."""
    if v <= 0:
        return float("-inf")
    return n_rows * math.log(v) + 2 * n_params + n_rows * (math.log(2 * math.pi) + 1.0)


def whiteness(residuals: np.ndarray, max_lag: int = WHITENESS_LAGS) -> dict[str, Any]:
    """Normalised autocorrelation of residuals at lags 1..max_lag against the 99 % band
    2.58 / sqrt(N). ``white`` is True when every lag lies inside the band (for truly white
    residuals that happens with probability about 0.99^max_lag); the Ljung-Box portmanteau p-value
    is given as a joint test."""
    e = np.asarray(residuals, dtype=float)
    e = e - e.mean()
    N = e.size
    max_lag = min(int(max_lag), N - 1)
    e0 = float(e @ e)
    if e0 == 0.0:
        acf = np.zeros(max_lag)
    else:
        acf = np.array([float(e[:-k] @ e[k:]) / e0 for k in range(1, max_lag + 1)])
    band = BAND_Z99 / math.sqrt(N)
    outside = np.flatnonzero(np.abs(acf) > band) + 1
    q = N * (N + 2) * float(np.sum(acf**2 / (N - np.arange(1, max_lag + 1))))
    return {
        "lags": max_lag,
        "band": band,
        "acf": acf.tolist(),
        "max_abs": float(np.max(np.abs(acf))) if acf.size else 0.0,
        "lags_outside": outside.tolist(),
        "white": bool(outside.size == 0),
        "ljung_box_q": q,
        "ljung_box_p": float(chdtrc(max_lag, q)),
    }


def _scored(data: IdentData | None, start: int) -> bool:
    return data is not None and len(data) > start + 1


@single_blas_thread()
def evaluate(fit: FitResult, est: IdentData, val: IdentData | None = None) -> dict[str, Any]:
    """All figures of one candidate as a JSON-able dict (fit in %, losses in y_unit^2)."""
    model = fit.model
    d = fit.n_params
    N = fit.n_rows
    v = loss(fit.residuals)
    s0 = fit.start
    one_est = predict(model, est.u, est.y, 1)
    free_est = simulate(model, est.u, est.y)
    poles = model.poles()
    b0, b0_std = float(model.B[0]), float(fit.std[model.n])
    row: dict[str, Any] = {
        "n": model.n,
        "m": model.m,
        "delay": int(model.delay),
        "matlab_orders": list(model.matlab_orders),
        "method": fit.method,
        "n_params": d,
        "n_rows": N,
        "fit_one_step_est_pct": fit_percent(est.y[s0:], one_est[s0:]),
        "fit_free_run_est_pct": fit_percent(est.y[s0:], free_est[s0:]),
        "fit_one_step_val_pct": None,
        "fit_free_run_val_pct": None,
        "mse": v,
        "fpe": fpe(v, N, d),
        "aic": aic(v, N, d),
        "condition": fit.condition,
        "whiteness": whiteness(fit.residuals),
        "poles": [[float(p.real), float(p.imag)] for p in poles],
        "max_pole_abs": float(np.max(np.abs(poles))),
        "stable": model.is_stable(),
        "dc_gain": model.dc_gain(),
        "B0": b0,
        "B0_std": b0_std,
        "B0_significant": bool(abs(b0) > SIGNIFICANCE_SIGMAS * b0_std),
        "A": model.A.tolist(),
        "B": model.B.tolist(),
        "A_std": fit.std[: model.n].tolist(),
        "B_std": fit.std[model.n :].tolist(),
        "noise_std": model.noise_std,
        "residual_bound": model.residual_bound,
        "y_offset": model.y_offset,
        "u_offset": model.u_offset,
    }
    s1 = model_start(model)
    if val is not None and _scored(val, s1):
        one_val = predict(model, val.u, val.y, 1)
        free_val = simulate(model, val.u, val.y)
        row["fit_one_step_val_pct"] = fit_percent(val.y[s1:], one_val[s1:])
        row["fit_free_run_val_pct"] = fit_percent(val.y[s1:], free_val[s1:])
    if fit.info:
        row["info"] = fit.info
    return row
