"""Deactuation metrics on synthetic signals whose answers are known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.experiments.metrics import METRIC_NAMES, deactuation_metrics

D = math.pi / 180


def _signal(values_deg, dt=0.02):
    y = np.asarray(values_deg, dtype=float) * D
    return np.arange(y.size) * dt, y


def test_piecewise_signal_hand_computed():
    # release at sample 2 from 10 deg; crosses to -3, back to +1, then settles at 0
    t, y = _signal([10, 10, 10, 5, 0, -3, -1, 1, 0.1, 0.0, 0.0])
    m = deactuation_metrics(t, y, release_index=2)
    assert m["release_angle_deg"] == pytest.approx(10.0, abs=1e-12)
    assert m["swing_deg"] == pytest.approx(13.0, abs=1e-12)
    assert m["overshoot_deg"] == pytest.approx(3.0, abs=1e-12)
    # first crossing below 0 at -3; after it, max 1 and min -3
    assert m["residual_vibration_deg"] == pytest.approx(4.0, abs=1e-12)
    # 2% band = 0.2 deg: last sample outside is the +1 deg sample, 5 samples after release
    assert m["settling_time_s"] == pytest.approx(5 * 0.02, abs=1e-12)
    # 1 deg band: last |e| > 1 is -3 (1.0 is not > 1), 3 samples after release
    assert m["settling_time_1deg_s"] == pytest.approx(3 * 0.02, abs=1e-12)
    e = np.abs([10, 5, 0, -3, -1, 1, 0.1, 0, 0])
    assert m["iae_deg_s"] == pytest.approx(np.trapezoid(e, dx=0.02), rel=1e-12)
    assert m["share_below_zero"] == pytest.approx(2 / 9, abs=1e-12)


def test_no_overshoot_and_negative_release_side():
    t, y = _signal([-20, -10, -5, -2, -1, -0.5, -0.2, 0.0])
    m = deactuation_metrics(t, y)
    assert m["release_angle_deg"] == pytest.approx(-20.0)
    assert m["overshoot_deg"] == 0.0
    assert m["residual_vibration_deg"] == 0.0
    assert m["share_below_zero"] == 0.0
    assert m["swing_deg"] == pytest.approx(20.0)


def test_damped_cosine_against_analytic_envelope():
    dt, zeta, wn = 1e-4, 0.2, 2 * math.pi * 3
    t = np.arange(0, 3, dt)
    wd = wn * math.sqrt(1 - zeta**2)
    y = (
        30
        * D
        * np.exp(-zeta * wn * t)
        * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    )
    m = deactuation_metrics(t, y)
    expected_overshoot = 30 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    assert m["overshoot_deg"] == pytest.approx(expected_overshoot, rel=1e-4)
    assert m["swing_deg"] == pytest.approx(30 + expected_overshoot, rel=1e-4)


def test_reference_offsets_are_subtracted():
    t, y = _signal([15, 10, 5, 4, 5, 5])
    m = deactuation_metrics(t, y, reference_rad=5 * D)
    assert m["release_angle_deg"] == pytest.approx(10.0)
    assert m["overshoot_deg"] == pytest.approx(1.0)


def test_histogram_counts_match_numpy():
    rng = np.random.default_rng(1)
    vals = rng.uniform(-12, 12, 500)
    vals[0] = 11.0
    t, y = _signal(vals)
    m = deactuation_metrics(t, y)
    expected, _ = np.histogram(vals, bins=np.arange(-10, 11, 1.0))
    assert m["histogram_counts"] == expected.tolist()
    assert set(METRIC_NAMES) <= set(m)


def test_bad_input_is_refused():
    t, y = _signal([1, 2, 3])
    with pytest.raises(ValueError, match="release_index = 5"):
        deactuation_metrics(t, y, release_index=5)
    y[1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        deactuation_metrics(t, y)
