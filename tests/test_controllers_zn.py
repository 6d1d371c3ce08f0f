"""Ziegler-Nichols (controllers.ziegler_nichols) on a plant whose Ku, Tu follow from Nyquist."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.base import ParameterError
from controllers.pid import PidController
from controllers.ziegler_nichols import (
    UltimateGainError,
    analyse_oscillation,
    find_ultimate_gain,
    zn_gains,
)

DT = 0.02
POLES = (0.9, 0.8, 0.7)
B = 0.01
DEN = np.poly(POLES)  # z^3 + d1 z^2 + d2 z + d3


def nyquist_reference() -> tuple[float, float]:
    """Ku = 1 / |G| and Tu = 2 pi Ts / w at the -180 deg crossing of G(z) = B / DEN(z)."""

    def phase(w: float) -> float:  # continuous phase of G(e^{jw}): minus sum of pole angles
        z = np.exp(1j * w)
        return -float(sum(np.angle(z - p) for p in POLES))

    lo, hi = 1e-6, math.pi  # phase goes monotonically from 0 to -3 pi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if phase(mid) > -math.pi else (lo, mid)
    w = 0.5 * (lo + hi)
    g = abs(B / np.polyval(DEN, np.exp(1j * w)))
    return 1.0 / g, 2.0 * math.pi / w * DT


def run_p_loop(K: float, n: int = 3000) -> np.ndarray:
    """u(k) = K (1 - y(k)); y(k+1) = -d1 y(k) - d2 y(k-1) - d3 y(k-2) + B u(k-2)."""
    a = -DEN[1:]
    y = np.zeros(n)
    yk, u = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    for k in range(n):
        y[k] = yk[0]
        u = [K * (1.0 - yk[0]), *u[:2]]
        yn = a[0] * yk[0] + a[1] * yk[1] + a[2] * yk[2] + B * u[2]
        if abs(yn) > 1e30:
            y[k + 1 :] = np.inf
            break
        yk = [yn, *yk[:2]]
    return y


def test_find_ultimate_gain_matches_nyquist() -> None:
    ku_ref, tu_ref = nyquist_reference()
    assert 2.0 < ku_ref < 5.0 and 0.3 < tu_ref < 0.7  # the plant is what the test assumes
    ku, tu = find_ultimate_gain(run_p_loop, DT)
    assert ku == pytest.approx(ku_ref, rel=0.01)
    assert tu == pytest.approx(tu_ref, rel=0.01)
    ku2, tu2 = find_ultimate_gain(run_p_loop, DT, gains_to_try=np.linspace(0.5, 6.0, 12))
    assert ku2 == pytest.approx(ku_ref, rel=0.01) and tu2 == pytest.approx(tu_ref, rel=0.01)


def test_coarse_grid_without_refinement_is_refused() -> None:
    with pytest.raises(UltimateGainError, match="ratio per period"):
        find_ultimate_gain(run_p_loop, DT, gains_to_try=[1.0, 5.0], refine=False)
    with pytest.raises(UltimateGainError, match="all decay"):
        find_ultimate_gain(run_p_loop, DT, gains_to_try=[0.5, 1.0])
    with pytest.raises(ParameterError, match="ascending"):
        find_ultimate_gain(run_p_loop, DT, gains_to_try=[2.0, 1.0])


def test_analyse_oscillation_on_synthetic_signals() -> None:
    t = np.arange(4000) * DT
    for ratio in (0.99, 1.0, 1.01):  # stays above 2 % of the excitation over the record
        period = 0.37
        y = 2.0 + ratio ** (t / period) * np.sin(2 * math.pi * t / period + 0.3)
        o = analyse_oscillation(y, DT)
        assert o.ratio_per_period == pytest.approx(ratio, rel=2e-3)
        # the mean of a growing or decaying window is off-centre, which biases the crossings
        assert o.period_s == pytest.approx(period, rel=2e-3 if ratio == 1.0 else 1e-2)
    assert analyse_oscillation(np.exp(-t), DT).ratio_per_period == 0.0
    # a sustained wiggle of 1 % of the excitation after a large transient is no oscillation
    wiggle = np.where(
        t < 5.0, 40.0 * np.exp(-t) * np.cos(17 * t), 0.2 * (-1.0) ** np.arange(t.size)
    )
    assert analyse_oscillation(wiggle, DT).ratio_per_period == 0.0
    assert analyse_oscillation(np.full(10, np.inf), DT).ratio_per_period == math.inf


def test_zn_rule_and_sigma_form() -> None:
    g = zn_gains(1000.0, 0.4)
    assert (g.kp, g.ti_s, g.td_s) == pytest.approx((600.0, 0.2, 0.05), rel=1e-12)
    assert g.sigma_form() == pytest.approx((30.0, 20.0, 100.0), rel=1e-12)


def test_sigma_form_pid_equals_parallel_pid() -> None:
    """gain * sigma == Kp (e + Td de + (1/Ti) sum e Ts) on an arbitrary error sequence."""
    g = zn_gains(1000.0, 0.4)
    p = g.pid_params(DT, brake_only=False, anti_windup=False, p_max_pa=1e12)
    c = PidController(p)
    rng = np.random.default_rng(3)
    thetas = 0.2 * np.cumsum(rng.normal(size=50)) * 0.05
    c.reset(float(thetas[0]), theta_ref_rad=0.0)
    e_prev, integ = -float(thetas[0]), 0.0
    for th in thetas:
        u = c.step(float(th), 0.0)
        e = -float(th)
        integ += e * DT
        parallel = g.kp * (e + g.td_s * (e - e_prev) / DT + integ / g.ti_s)
        assert u == pytest.approx(parallel, rel=1e-9, abs=1e-9)
        e_prev = e


def test_saturating_loop_limit_cycles_above_ku() -> None:
    """With |u| <= 2 every gain above Ku gives a bounded limit cycle; Ku is still its onset."""
    a = -DEN[1:]

    def run_sat(K: float, n: int = 3000) -> np.ndarray:
        y = np.zeros(n)
        yk, u = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        for k in range(n):
            y[k] = yk[0]
            u = [float(np.clip(K * (1.0 - yk[0]), -2.0, 2.0)), *u[:2]]
            yk = [a[0] * yk[0] + a[1] * yk[1] + a[2] * yk[2] + B * u[2], *yk[:2]]
        return y

    assert np.all(np.isfinite(run_sat(20.0))) and np.ptp(run_sat(20.0)[-500:]) > 0.1
    ku_ref, tu_ref = nyquist_reference()
    ku, tu = find_ultimate_gain(run_sat, DT, gains_to_try=[1.0, 2.0, 4.0, 8.0, 16.0])
    assert ku == pytest.approx(ku_ref, rel=0.01) and tu == pytest.approx(tu_ref, rel=0.01)
