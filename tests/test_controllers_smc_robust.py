"""The robust SMC variant (the default) on an exact ARX plant simulated here (eq. 2).

Recurrences it must enforce: with no disturbance the eq. 7 impedance exactly; with a constant
disturbance d and G = 0 the surface residual s(k) = c3 (d - d_hat(k)), where d_hat is the
two-sample mean of the one-step residuals d(k-1), d(k-2) passed through the first-order low-pass
of weight lambda = Ts / (tau + Ts) - so s decays as (1 - lambda)^k; with the default G the same
minus G g(k) sat(s(k-1) / delta), g halving at each crossing of the surface.

Robustness: with the plant's input gain off by -30 % / +30 % or an unmodelled input lag of a
quarter or half a period. Without clipping and deadband, and once the switching gain has halved
away at the crossings of the surface, the loop is linear time-invariant with no excitation but
its state, so "bounded and settles" is the statement that its poles are inside the unit circle;
checked on the response, and contrasted with the paper variant, which diverges at gain x1.6 or
half a period of lag.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.arx_model import ArxModel
from controllers.impedance import ImpedanceSpec
from controllers.smc import SmcController, SmcParams

DT = 0.02
M_, B_, K_ = 1.0, 25.0, 500.0
C1, C2, C3 = M_ / DT**2, -2 * M_ / DT**2 - B_ / DT, M_ / DT**2 + B_ / DT + K_  # eq. 7 by hand
DEN = np.polymul([1.0, -2 * 0.95 * math.cos(0.25), 0.95**2], [1.0, -0.6])
A = -DEN[1:]
B = np.array([2e-7, 1e-7, 0.5e-7])
TAU = 0.025
LAM = DT / (TAU + DT)


def closed_loop(params, n, theta0=0.3, d=0.0, gain=1.0, lag=0.0):
    """theta(0..n) with the plant y(k+1) = A y + gain B w(k - j) + d, where the plant's input
    w(k) = (1 - lag) u(k) + lag u(k-1) lags the command by ``lag`` periods (a valve delay)."""
    model = ArxModel(A=A, B=B, dt=DT, residual_bound=1e-4)
    ctl = SmcController(model, ImpedanceSpec(M_, B_, K_), params)
    u0 = theta0 * (1.0 - A.sum()) / (gain * B.sum())
    ctl.reset(theta0, u0, theta_ref_rad=0.0)
    y = [theta0] * 3
    u = [u0] * 4
    th, s = [theta0], []
    for _ in range(n):
        cmd = ctl.step(y[0], 0.0)
        s.append(ctl.signals()["s"])
        u = [cmd, *u[:-1]]
        w = (1.0 - lag) * np.asarray(u[:3]) + lag * np.asarray(u[1:])
        y_next = float(np.dot(A, y)) + gain * float(np.dot(B, w)) + d
        y = [y_next, *y[:-1]]
        th.append(y_next)
    return np.array(th), np.array(s)


def exact(**kw) -> SmcParams:
    """No clipping, no deadband; the eq. 7 surface on e (no reference model) and the gain
    halving per crossing, unless ``kw`` says otherwise: the recurrences below are of that law."""
    kw = {"reference_model": False, "gain_decay": 0.5, **kw}
    return SmcParams(p_max_pa=1e12, command_deadband_pa=0.0, **kw)


def test_defaults_are_the_robust_variant() -> None:
    p = SmcParams()
    assert (p.variant, p.gain_ratio, p.gain_decay, p.dhat_filter_s) == ("robust", 0.3, 0.7, TAU)
    assert p.dhat_nyquist_zero and p.command_deadband_pa == 2000.0
    assert p.reference_model and p.tracking_pole == 0.7
    q = SmcParams(variant="paper")
    assert (q.gain_ratio, q.gain_decay, q.dhat_filter_s, q.command_deadband_pa) == (0.8, 1, 0, 0)
    assert not q.dhat_nyquist_zero


def test_no_disturbance_follows_eq7_exactly() -> None:
    th, _ = closed_loop(exact(), 80)
    e = np.concatenate(([th[0]], th))  # e(-1) = e(0): released at rest
    res = C1 * e[:-2] + C2 * e[1:-1] + C3 * e[2:]
    np.testing.assert_allclose(res, 0.0, atol=1e-9 * C3 * 0.3)


def test_default_on_an_exact_plant_is_the_eq7_free_response() -> None:
    """Reference model on (the default): theta follows the eq. 7 free response from the release
    at rest, computed here by the recurrence c1 e(k-1) + c2 e(k) + c3 e(k+1) = 0."""
    th, _ = closed_loop(SmcParams(p_max_pa=1e12, command_deadband_pa=0.0), 80)
    free = [0.3, 0.3]
    for _ in range(80):
        free.append(-(C1 * free[-2] + C2 * free[-1]) / C3)
    np.testing.assert_allclose(th, free[1:], rtol=0.0, atol=1e-9 * 0.3)


def filtered_estimate(d: float, n: int) -> np.ndarray:
    """d_hat(k): d_raw(0) = 0 (onset), d_raw(k >= 1) = d; two-sample mean; low-pass, f(0) = 0."""
    raw = np.full(n, d)
    raw[0] = 0.0
    mean = 0.5 * (raw + np.concatenate(([raw[0]], raw[:-1])))
    f = np.zeros(n)
    for k in range(1, n):
        f[k] = f[k - 1] + LAM * (mean[k] - f[k - 1])
    return f


def test_constant_disturbance_residual_is_the_filtered_estimate_error() -> None:
    d, n = 1e-3, 60
    th, _ = closed_loop(exact(gain_ratio=0.0), n, d=d)
    e = np.concatenate(([th[0]], th))
    res = C1 * e[:-2] + C2 * e[1:-1] + C3 * e[2:]  # s(k), k = 0..n-1
    f = filtered_estimate(d, n)
    np.testing.assert_allclose(res, C3 * (d - f), rtol=1e-7, atol=1e-9 * C3 * d)
    assert abs(res[-1]) < 1e-6 * C3 * d  # decays as (1 - lambda)^k


def test_adaptive_switching_gain_halves_at_each_crossing_of_the_surface() -> None:
    """s(k) = c3 (d - d_hat(k)) - G g(k) sat(s(k-1) / delta), g(k) = 0.5^(crossings so far),
    with the rule delta = c3 D / (1 - a), G = a delta, D = 2 residual_bound (a = 0.8 given)."""
    d, n = 5e-4, 80
    th, _ = closed_loop(exact(gain_ratio=0.8), n, d=d)
    e = np.concatenate(([th[0]], th))
    res = C1 * e[:-2] + C2 * e[1:-1] + C3 * e[2:]
    delta = C3 * 2e-4 / (1.0 - 0.8)
    G = 0.8 * delta
    f = filtered_estimate(d, n)
    g, expected = 1.0, [C3 * (d - f[0])]  # step 0: s(-1) taken as 0
    for k in range(1, n):
        if k >= 2 and res[k - 1] * res[k - 2] < 0.0:
            g *= 0.5
        sat = min(1.0, max(-1.0, res[k - 1] / delta))
        expected.append(C3 * (d - f[k]) - G * g * sat)
    np.testing.assert_allclose(res, expected, rtol=1e-7, atol=1e-9 * C3 * d)
    assert np.any(np.diff(np.sign(res[1:])) != 0)  # the surface was crossed: the decay acted


@pytest.mark.parametrize(("gain", "lag"), [(0.7, 0.0), (1.3, 0.0), (1.0, 0.25), (1.0, 0.5)])
def test_mismatched_plant_stays_bounded_and_settles(gain: float, lag: float) -> None:
    th, _ = closed_loop(SmcParams(p_max_pa=1e12), 300, gain=gain, lag=lag)
    assert np.all(np.isfinite(th))
    assert np.max(np.abs(th)) <= 1.5 * 0.3
    assert np.max(np.abs(th[-50:])) < 1e-3 * 0.3


@pytest.mark.parametrize(("gain", "lag"), [(1.5, 0.0), (1.0, 0.5)])
def test_the_paper_variant_has_the_smaller_margin(gain: float, lag: float) -> None:
    """Where the robust default settles, the paper's a = 0.8 layer grows without bound.
    (At gain x1.6 the default with the reference model keeps a bounded 6e-4 rad oscillation
    instead of settling; the gain halving alone settled there: docs/control.md.)"""
    th, _ = closed_loop(SmcParams(p_max_pa=1e12), 300, gain=gain, lag=lag)
    assert np.max(np.abs(th[-50:])) < 1e-3 * 0.3
    with pytest.raises(ValueError, match="theta_rad"):  # diverges past the plausible 90 deg
        closed_loop(SmcParams(variant="paper", p_max_pa=1e12), 300, gain=gain, lag=lag)


def test_registry_builds_either_variant_by_key() -> None:
    from controllers.registry import build_controller

    model = ArxModel(A=A, B=B, dt=DT, residual_bound=1e-4)
    imp = {"m": M_, "b": B_, "k_bar": K_}
    paper = build_controller("smc", dt=DT, model=model, variant="paper", **imp)
    robust = build_controller("smc", dt=DT, model=model, **imp)
    assert paper.params.variant == "paper" and paper.params.gain_decay == 1.0
    assert robust.params.variant == "robust" and robust.params.gain_decay == 0.7
