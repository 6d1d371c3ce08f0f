"""Ziegler-Nichols that noise cannot fool: refusal on pure noise, and Ku, Tu of a third-order
plant from its Nyquist crossing (computed here from the poles, independently of the code), with
and without measurement noise of 0.02 (about 5 % of the limit-cycle amplitude near Ku).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.ziegler_nichols import (
    UltimateGainError,
    analyse_oscillation,
    find_ultimate_gain,
)

DT = 0.02
POLES = (0.9, 0.8, 0.7)
GAIN = 0.01
DEN = np.poly(POLES)
U_MAX = 60.0  # actuator limit: above Ku the loop limit-cycles instead of diverging


def nyquist_reference() -> tuple[float, float]:
    """Ku = 1 / |G|, Tu = 2 pi Ts / w at the -180 deg crossing of G(z) = GAIN / DEN(z)."""

    def phase(w: float) -> float:
        return -float(sum(np.angle(np.exp(1j * w) - p) for p in POLES))

    lo, hi = 1e-6, math.pi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if phase(mid) > -math.pi else (lo, mid)
    w = 0.5 * (lo + hi)
    return 1.0 / abs(GAIN / np.polyval(DEN, np.exp(1j * w))), 2.0 * math.pi / w * DT


def p_loop(noise_std: float, seed: int = 1, n: int = 1500):
    """u(k) = clip(K (1 - y_measured(k))), y = GAIN / DEN(z) u, y_measured = y + noise."""
    a = -DEN[1:]

    def run(K: float) -> np.ndarray:
        rng = np.random.default_rng(seed)
        yk, u = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        out = np.empty(n)
        for k in range(n):
            ym = yk[0] + noise_std * rng.standard_normal()
            out[k] = ym
            u = [min(max(K * (1.0 - ym), -U_MAX), U_MAX), *u[:2]]
            yk = [a[0] * yk[0] + a[1] * yk[1] + a[2] * yk[2] + GAIN * u[2], *yk[:2]]
        return out

    return run


@pytest.mark.parametrize("noise_std", [0.0, 0.02])
def test_ultimate_gain_matches_nyquist_with_and_without_noise(noise_std: float) -> None:
    ku_ref, tu_ref = nyquist_reference()
    gains = [0.5 * 1.25**i for i in range(25)]
    ku, tu = find_ultimate_gain(p_loop(noise_std), DT, gains_to_try=gains, gain_rtol=0.01,
                                ratio_tol=0.02)  # fmt: skip
    assert ku == pytest.approx(ku_ref, rel=0.05)
    assert tu == pytest.approx(tu_ref, rel=0.05)


def test_pure_noise_is_refused() -> None:
    rng = np.random.default_rng(3)

    def noise_only(K: float) -> np.ndarray:
        return 0.01 * rng.standard_normal(600)

    with pytest.raises(UltimateGainError, match="no sustained oscillation found"):
        find_ultimate_gain(noise_only, DT, gains_to_try=[1e3 * 2.0**i for i in range(12)])


def test_noise_alone_is_no_oscillation_but_a_noisy_sine_is() -> None:
    rng = np.random.default_rng(5)
    t = np.arange(1000) * DT
    noise = 0.05 * rng.standard_normal(t.size)
    assert analyse_oscillation(noise, DT).ratio_per_period == 0.0
    period = 0.3
    o = analyse_oscillation(np.sin(2 * math.pi * t / period) + noise, DT)
    assert o.ratio_per_period == pytest.approx(1.0, abs=0.03)
    assert o.period_s == pytest.approx(period, rel=0.02)


def test_zn_rule_table() -> None:
    """Published ZN variants (Kp/Ku, Ti/Tu, Td/Tu): 0.6, 1/2, 1/8; 0.33, 1/2, 1/3; 0.2, 1/2, 1/3."""
    from controllers.base import ParameterError
    from controllers.ziegler_nichols import zn_gains

    for rule, (kp, ti, td) in {
        "classic": (600.0, 0.2, 0.05),
        "some-overshoot": (330.0, 0.2, 0.4 / 3.0),
        "no-overshoot": (200.0, 0.2, 0.4 / 3.0),
    }.items():
        g = zn_gains(1000.0, 0.4, rule)
        assert (g.kp, g.ti_s, g.td_s) == pytest.approx((kp, ti, td), rel=1e-12)
    with pytest.raises(ParameterError, match="rule = 'pessen'"):
        zn_gains(1000.0, 0.4, "pessen")
