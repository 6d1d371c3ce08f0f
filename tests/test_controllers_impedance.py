"""Target impedance (controllers.impedance) against hand-computed values (eq. 7)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.base import ParameterError
from controllers.impedance import DiscreteImpedance, ImpedanceSpec


def test_coefficients_by_hand() -> None:
    # m = 1, b = 20, k = 500, T = 0.02: M = 1/0.0004 = 2500, B = -5000 - 1000, K = 2500 + 1000 + 500
    d = ImpedanceSpec(1.0, 20.0, 500.0).discretize(0.02)
    assert (d.c1, d.c2, d.c3) == pytest.approx((2500.0, -6000.0, 4000.0), rel=1e-12)
    assert d.dt == 0.02
    assert d.is_stable()
    assert ImpedanceSpec.from_force_gain(1.0, 25.0, 600.0, 2.0, 50.0).k_bar == 500.0


def test_free_response_equals_independent_recurrence() -> None:
    d = ImpedanceSpec(1.0, 20.0, 500.0).discretize(0.02)
    e = d.free_response(0.3, 50)
    ref = [0.3, 0.3]  # e(-1), e(0)
    for _ in range(50):
        ref.append((6000.0 * ref[-1] - 2500.0 * ref[-2]) / 4000.0)
    np.testing.assert_allclose(e, ref[1:], rtol=1e-12, atol=1e-15)
    assert e[1] == pytest.approx(0.3 * 3500.0 / 4000.0, rel=1e-12)
    th = d.theta_free_response(0.3, 50, theta_ref_rad=0.1)
    np.testing.assert_allclose(th, 0.1 + d.free_response(0.2, 50), rtol=1e-12)


def test_backward_euler_converges_to_continuous_response() -> None:
    """For small T the discrete model approaches the exact solution of m e'' + b e' + k e = 0."""
    spec = ImpedanceSpec(1.0, 20.0, 500.0)
    wn, z = spec.natural_frequency_rad_s(), spec.damping_ratio()
    wd = wn * math.sqrt(1 - z * z)
    t_end, T = 0.3, 1e-4
    n = round(t_end / T)
    e = spec.discretize(T).free_response(1.0, n)[-1]
    exact = math.exp(-z * wn * t_end) * (math.cos(wd * t_end) + z * wn / wd * math.sin(wd * t_end))
    assert e == pytest.approx(exact, abs=2e-3)


def test_validation_names_parameters() -> None:
    with pytest.raises(ParameterError, match=r"m = 0\.0; allowed: \(0\.0, inf\)"):
        ImpedanceSpec(0.0, 20.0, 500.0)
    with pytest.raises(ParameterError, match=r"b = nan; allowed: finite"):
        ImpedanceSpec(1.0, math.nan, 500.0)
    with pytest.raises(ParameterError, match=r"dt = -0\.02 s"):
        ImpedanceSpec(1.0, 20.0, 500.0).discretize(-0.02)
    with pytest.raises(ParameterError, match=r"c3 = 0\.0"):
        DiscreteImpedance(1.0, -2.0, 0.0, 0.02)
    with pytest.raises(ParameterError, match="n_steps"):
        ImpedanceSpec(1.0, 20.0, 500.0).discretize(0.02).free_response(0.1, -1)
