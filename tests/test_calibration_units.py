"""Calibration building blocks against closed forms: the spline delay, the covariance of a linear
least-squares problem, parameter bounds from the config's ranges, latency snapping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.calibration import CalibrationError
from twin.calibration.identifiability import analyse
from twin.calibration.parameters import (
    ParamSpec,
    make_specs,
    parse_keys,
    starts,
    with_latency,
)
from twin.calibration.replay import delayed
from twin.physics.config import TwinConfig, load_config


def test_spline_delay_matches_a_delayed_sine():
    w = 2 * math.pi * 3.4  # about the body's first mode
    grid = np.arange(0, 2.0, 0.005)
    y = np.sin(w * grid)
    t = np.arange(0.1, 1.9, 0.02)
    lat = 0.0123  # off the grid
    got, d = delayed(grid, y, lat, t)
    # cubic interpolation error ~ h^4 w^4 / 384 = 2e-5 at h = 5 ms
    np.testing.assert_allclose(got, np.sin(w * (t - lat)), atol=5e-5)
    np.testing.assert_allclose(d, -w * np.cos(w * (t - lat)), atol=5e-3 * w)
    # before the first sample the signal is held
    got0, d0 = delayed(grid, y, 0.05, np.array([0.01]))
    assert got0[0] == pytest.approx(y[0]) and d0[0] == 0.0


def _lin_spec(key: str) -> ParamSpec:
    return ParamSpec(key, *key.split("."), "-", 1.0, False, 1.0, -10.0, 10.0)


def test_covariance_of_linear_least_squares():
    """r = J z - y with white noise: cov = s^2 (J^T J)^-1, s^2 = ||r||^2 / (n - p)."""
    rng = np.random.default_rng(1)
    n = 400
    jac = np.column_stack([np.ones(n), np.linspace(0, 1, n)])
    y = jac @ np.array([0.3, -0.2]) + 0.05 * rng.standard_normal(n)
    z, *_ = np.linalg.lstsq(jac, y, rcond=None)
    r = jac @ z - y
    specs = [_lin_spec("body.a"), _lin_spec("body.b")]
    out = analyse(specs, z, r, jac, np.zeros(n, int), ["angle"])
    s2 = r @ r / (n - 2)
    cov = s2 * np.linalg.inv(jac.T @ jac)
    np.testing.assert_allclose(out.std, np.sqrt(np.diag(cov)), rtol=1e-10)
    corr = cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1])
    assert out.correlation[0, 1] == pytest.approx(corr, rel=1e-10)
    assert out.warnings == [] and out.determined == [True, True]


def test_two_channels_reduce_to_one_when_equal():
    rng = np.random.default_rng(2)
    n = 200
    jac = rng.standard_normal((2 * n, 2))
    r = 0.1 * rng.standard_normal(2 * n)
    specs = [_lin_spec("body.a"), _lin_spec("body.b")]
    z = np.zeros(2)
    one = analyse(specs, z, r, jac, np.zeros(2 * n, int), ["angle"])
    # same noise level in both channels: the sandwich equals s^2 (J^T J)^-1 up to s_c vs s
    two = analyse(specs, z, r, jac, np.repeat([0, 1], n), ["angle", "p0"])
    np.testing.assert_allclose(two.std, one.std, rtol=0.1)


def test_collinear_parameters_warn_and_are_not_determined():
    n = 100
    x = np.linspace(0, 1, n)
    jac = np.column_stack([x, 2 * x + 1e-9 * np.sin(7 * x), np.ones(n)])
    r = 0.01 * np.sin(13 * x)
    specs = [_lin_spec("body.a"), _lin_spec("body.b"), _lin_spec("body.c")]
    out = analyse(specs, np.zeros(3), r, jac, np.zeros(n, int), ["angle"])
    assert out.determined[:2] == [False, False]
    assert any("body.a" in w and "body.b" in w for w in out.warnings)


def test_std_larger_than_value_is_not_determined():
    n = 50
    jac = np.ones((n, 1)) * 1e-3
    r = np.ones(n) * 0.1
    spec = [ParamSpec("body.a", "body", "a", "-", 0.01, False, 0.01, -1.0, 1.0)]
    out = analyse(spec, np.zeros(1), r, jac, np.zeros(n, int), ["angle"])
    assert out.determined == [False]
    assert "exceeds its scale 0.01" in out.warnings[0]


def test_bounds_come_from_the_config_ranges():
    cfg = TwinConfig()
    keys = parse_keys("body.poisson_ratio,sensor.latency_s,youngs_modulus_pa", "valves")
    assert keys[-1] == "body.youngs_modulus_pa"
    nu, lat, e = make_specs(cfg, keys, 0.02)
    assert nu.log and nu.upper < 0.5  # lt = 0.5 in the config
    assert not lat.log and lat.lower == 0.0 and lat.upper <= 1.0  # ge 0, le 1 s
    assert lat.scale == pytest.approx(0.005)  # a zero time scales with a quarter period
    assert e.lower == pytest.approx(69e3 / 100) and e.upper == pytest.approx(69e3 * 100)
    for s in (nu, lat, e):
        assert s.to_value(s.to_z(s.lower * 0.5 + s.upper * 0.5)) == pytest.approx(
            s.lower * 0.5 + s.upper * 0.5
        )


def test_bad_parameter_names():
    with pytest.raises(CalibrationError, match=r"parameter 'body\.nope'"):
        parse_keys("body.nope", "valves")
    with pytest.raises(CalibrationError, match=r"body\.n_segments = 5 is not a continuous number"):
        make_specs(TwinConfig(), ["body.n_segments"], 0.02)
    with pytest.raises(CalibrationError, match="given twice"):
        parse_keys("body.plate_mass_kg,plate_mass_kg", "valves")


def test_starts_are_deterministic_for_a_seed():
    specs = make_specs(TwinConfig(), parse_keys(None, "valves"), 0.02)
    a, b, c = starts(specs, 4, 7), starts(specs, 4, 7), starts(specs, 4, 8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[1:], c[1:])
    lo = np.array([s.z_bounds[0] for s in specs])
    assert np.all(a > lo)  # strictly inside: the latency starts off its bound 0


def test_latency_is_written_where_the_config_accepts_it(tmp_path):
    cfg, lat = with_latency(TwinConfig(), 0.0163)
    # the twin realises latencies in whole 1 ms physics steps: the nearest one
    assert lat == pytest.approx(0.016, abs=1e-12)
    path = tmp_path / "c.toml"
    path.write_text(cfg.to_toml())
    assert load_config(path).sensor.latency_s == pytest.approx(lat, rel=1e-12)


def test_per_chamber_keys_parse_and_refuse_in_one_line():
    from twin.calibration.parameters import make_specs, parse_keys, with_values
    from twin.physics.config import TwinConfig

    keys = parse_keys("youngs_modulus_pa,chamber_area_deviation[2]", "valves")
    assert keys == ["body.youngs_modulus_pa", "body.chamber_area_deviation[2]"]
    spec = make_specs(TwinConfig(), keys, 0.02)[1]
    assert (spec.initial, spec.lower, spec.upper, spec.log) == (0.0, -0.2, 0.2, False)
    cfg = with_values(TwinConfig(), {"body.chamber_area_deviation[2]": 0.03,
                                     "body.chamber_area_deviation[4]": -0.01})  # fmt: skip
    assert cfg.body.chamber_area_deviation == (0.0, 0.0, 0.03, 0.0, -0.01, 0.0)
    for bad, msg in (("body.chamber_area_deviation[6]", r"index 6; allowed: 0\.\.5"),
                     ("body.youngs_modulus_pa[1]", r"is a single number")):  # fmt: skip
        with pytest.raises(CalibrationError, match=msg):
            parse_keys(bad, "valves")


def _zero_deviation_fit(noise: float, seed: int = 0):
    """Linear least squares for chamber 3's area deviation whose truth is 0 (a symmetric robot):
    the estimate is noise only, so |value| is about one std."""
    spec = make_specs(TwinConfig(), ["body.chamber_area_deviation[3]"], 0.01)
    rng = np.random.default_rng(seed)
    n = 200
    jac = np.linspace(0.5, 1.5, n)[:, None]
    y = noise * rng.standard_normal(n)  # J z_true + noise, z_true = 0
    z, *_ = np.linalg.lstsq(jac, y, rcond=None)
    return spec, z, jac @ z - y, jac


def test_a_deviation_near_zero_is_judged_on_its_prior_not_its_value():
    from twin.calibration.parameters import std_scale
    from twin.physics.consider import ConsiderPriors

    spec, z, r, jac = _zero_deviation_fit(noise=5.0)
    n = r.size
    out = analyse(spec, z, r, jac, np.zeros(n, int), ["angle"])
    # closed form: std = s / sqrt(J^T J) in z, times the spec's 0.01 per unit z
    s = math.sqrt(r @ r / (n - 1))
    std = 0.01 * s / math.sqrt(float(jac[:, 0] @ jac[:, 0]))
    assert out.std[0] == pytest.approx(std, rel=1e-10)
    assert abs(out.values[0]) < out.std[0] < 0.03  # the old rule (std > |value|) flagged this
    assert out.determined == [True] and out.warnings == []
    # a std beyond the prior sigma (area 0.03): the logs say less than the prior knew
    spec, z, r, jac = _zero_deviation_fit(noise=60.0)
    out = analyse(spec, z, r, jac, np.zeros(n, int), ["angle"])
    assert 0.03 < out.std[0] < 0.1
    assert out.determined == [False] and "exceeds its scale 0.03" in out.warnings[0]
    # the scale follows the prior the user gives (--consider-area-sigma 0.1)
    wide = [std_scale(spec[0], ConsiderPriors(area_sigma=0.1))]
    assert wide == [pytest.approx(0.1, rel=1e-12)]
    out = analyse(spec, z, r, jac, np.zeros(n, int), ["angle"], scales=wide)
    assert out.determined == [True]
