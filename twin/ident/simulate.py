"""Free-run simulation and k-step prediction of an :class:`ArxModel` on absolute signals.

Signals are in the model's units (softtwin: y [rad], u [Pa]); the model's offsets are subtracted
on the way in and added on the way out. The first ``first_target(n, m, delay)`` samples are the
initial conditions: predictions there equal the measurement and no fit is scored on them.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter, lfiltic

from controllers.arx_model import ArxModel
from twin.ident.data import IdentificationError
from twin.ident.regressors import first_target


def model_start(model: ArxModel) -> int:
    """First sample index a simulation or prediction of ``model`` scores."""
    return first_target(model.n, model.m, int(model.delay))


def _filter(model: ArxModel) -> tuple[np.ndarray, np.ndarray]:
    b = np.concatenate((np.zeros(1 + int(model.delay)), model.B))
    a = np.concatenate(([1.0], -model.A))
    return b, a


def _check(model: ArxModel, u: np.ndarray, y: np.ndarray) -> int:
    if u.shape != y.shape or u.ndim != 1:
        raise IdentificationError(f"u and y must be 1-D of equal length, got {u.shape}, {y.shape}")
    t0 = model_start(model)
    if u.size <= t0:
        raise IdentificationError(
            f"{u.size} samples are too few to simulate orders (n={model.n}, m={model.m},"
            f" delay={model.delay}); need more than {t0}"
        )
    return t0


def simulate(model: ArxModel, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Free-run output [y_unit] for input ``u``; only ``y[:model_start(model)]`` is used (as
    initial conditions), later samples of ``y`` never enter the simulation."""
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    t0 = _check(model, u, y)
    v = u - model.u_offset
    yd = y - model.y_offset
    b, a = _filter(model)
    # lfiltic wants the most recent past sample first.
    zi = lfiltic(b, a, yd[t0 - model.n : t0][::-1], v[t0 - (b.size - 1) : t0][::-1])
    out = np.empty_like(yd)
    out[:t0] = yd[:t0]
    out[t0:], _ = lfilter(b, a, v[t0:], zi=zi)
    return out + model.y_offset


def predict(model: ArxModel, u: np.ndarray, y: np.ndarray, k: int = 1) -> np.ndarray:
    """k-step-ahead prediction [y_unit]: yhat(t | measurements up to t - k), inputs known.

    k = 1 is the one-step prediction; k >= len(y) equals :func:`simulate`.
    """
    if int(k) != k or k < 1:
        raise IdentificationError(f"prediction horizon k = {k!r}; allowed: integer >= 1")
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    t0 = _check(model, u, y)
    N = y.size
    if k >= N - t0:
        return simulate(model, u, y)
    v = u - model.u_offset
    yd = y - model.y_offset
    drive = np.zeros(N)
    for j, bj in enumerate(model.B):
        lag = 1 + int(model.delay) + j
        drive[lag:] += bj * v[: N - lag]
    # recent[-1 - i] is the prediction h - 1 - i steps ahead; horizon 0 is the measurement itself.
    recent: list[np.ndarray] = [yd]
    for h in range(1, int(k) + 1):
        p = drive.copy()
        for i, ai in enumerate(model.A):
            src = recent[-1 - i] if h - 1 - i > 0 else yd
            p[1 + i :] += ai * src[: N - 1 - i]
        p[:t0] = yd[:t0]
        recent = [*recent[-(model.n - 1) :], p] if model.n > 1 else [p]
    return recent[-1] + model.y_offset


def _norm(x: np.ndarray) -> float:
    # Not np.linalg.norm: its threaded BLAS call stalls for milliseconds on a busy 2-core machine.
    return math.sqrt(float(np.einsum("i,i->", x, x)))


def fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """100 (1 - ||y - yhat|| / ||y - mean y||) [%]; -inf for a constant y that is missed."""
    y = np.asarray(y, dtype=float)
    yhat = np.asarray(yhat, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        den = _norm(y - y.mean())
        num = _norm(y - yhat)
    if not np.isfinite(num):
        return float("-inf")
    if den == 0.0:
        return 100.0 if num == 0.0 else float("-inf")
    return 100.0 * (1.0 - num / den)
