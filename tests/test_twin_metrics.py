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


# ---- issue 20: limit-cycle detector, eq. 7 tracking error, beats open loop with margins -------
from twin.experiments.metrics import (  # noqa: E402
    BEAT_FLOORS,
    beats_open_loop,
    impedance_tracking_rms_deg,
    limit_cycle_metrics,
)


def test_limit_cycle_of_a_sinusoid_is_its_peak_to_peak_and_switch_rate():
    # 4 deg amplitude at 5 Hz for 2 s, sampled at 1 kHz: the last 0.5 s holds 2.5 periods, so
    # the peak-to-peak is 2 A = 8 deg; one valve toggling at every sign change of the sine
    # (10 per second) and a second one every 0.1 s (10 per second) give 20 switches per second
    dt = 1e-3
    t = np.arange(0, 2.0 + dt / 2, dt)
    y = 4.0 * D * np.sin(2 * math.pi * 5.0 * t + 0.3)
    valves = np.zeros((t.size, 6), dtype=np.int8)
    valves[:, 0] = np.where(y > 0, 1, 3)
    valves[:, 1] = np.where(np.floor(t / 0.1 + 0.5) % 2 == 0, 2, 3)
    lc = limit_cycle_metrics(t, y, valves)
    # sampled peaks lie within half a sample of the true ones: 2 A (1 - cos(pi f dt)) below
    assert lc["last_p2p_deg"] == pytest.approx(8.0, abs=8.0 * (1 - math.cos(math.pi * 5 * dt)))
    # sign changes of sin(2 pi 5 t + 0.3) in [1.5, 2.0]: 5 of them; flips of valve 1: 5
    assert lc["last_switches_per_s"] == pytest.approx(10 / 0.5, abs=1e-12)
    assert lc["limit_cycle"] is True


def test_a_decayed_response_with_resting_valves_is_no_limit_cycle():
    t = np.arange(0, 2.0 + 1e-9, 0.02)
    y = 30 * D * np.exp(-8.0 * t) * np.cos(15.0 * t)  # 30 * e^-12 < 1e-4 deg after 1.5 s
    lc = limit_cycle_metrics(t, y, np.full((t.size, 6), 3, dtype=np.int8))
    assert lc["last_p2p_deg"] < 1e-3
    assert lc["last_switches_per_s"] == 0.0 and lc["limit_cycle"] is False
    # valves chattering at rest alone are a limit cycle too (26 toggles in 0.5 s: 52/s)
    v = np.full((t.size, 6), 3, dtype=np.int8)
    v[-26:, 2] = np.tile([1, 3], 13)
    assert limit_cycle_metrics(t, y, v)["limit_cycle"] is True
    with pytest.raises(ValueError, match="window_s"):
        limit_cycle_metrics(t, y, window_s=5.0)


def test_a_slow_decay_above_the_threshold_is_no_limit_cycle_a_steady_swing_is():
    # exp(-a t) with a = 1/s loses 1 - e^-0.5 = 39 % of its peak to peak per 0.5 s window: a
    # decay; the same swing at constant amplitude is sustained
    dt = 1e-3
    t = np.arange(0, 2.0 + dt / 2, dt)
    carrier = np.sin(2 * math.pi * 4.0 * t)
    decaying = limit_cycle_metrics(t, 3.0 * D * np.exp(-1.0 * t) * carrier)
    assert decaying["last_p2p_deg"] > 1.0 and decaying["limit_cycle"] is False
    ratio = decaying["last_p2p_deg"] / decaying["previous_p2p_deg"]
    assert ratio == pytest.approx(math.exp(-0.5), rel=0.02)
    steady = limit_cycle_metrics(t, 3.0 * D * carrier)
    assert steady["limit_cycle"] is True


def _eq7_closed_form(m, b, k, T, e0, n):
    """e(0..n) of c1 e(k-1) + c2 e(k) + c3 e(k+1) = 0, e(-1) = e(0) = e0, from its roots."""
    c1, c2, c3 = m / T**2, -2 * m / T**2 - b / T, m / T**2 + b / T + k
    z1, z2 = np.roots([c3, c2, c1]).astype(complex)
    # e(k) = A z1^k + B z2^k with A + B = e0 and A / z1 + B / z2 = e0
    A = e0 * (1 - 1 / z2) / (1 / z1 - 1 / z2)
    B = e0 - A
    k_ = np.arange(n + 1)
    return np.real(A * z1**k_ + B * z2**k_)


@pytest.mark.parametrize(("m", "b", "k"), [(1.0, 25.0, 500.0), (4.0, 10.0, 1000.0)])
def test_impedance_tracking_rms_against_eq7_in_closed_form(m, b, k):
    dt, n, k0, e0 = 0.02, 50, 5, 30 * D
    target = _eq7_closed_form(m, b, k, dt, e0, n + 20)
    y = np.r_[np.full(k0, e0), target]
    assert impedance_tracking_rms_deg(dt, y, k0, m, b, k) == pytest.approx(0.0, abs=1e-9)
    # a constant 1.5 deg offset after the release sample: RMS = 1.5 sqrt(n / (n + 1)) by hand
    y2 = y.copy()
    y2[k0 + 1 :] += 1.5 * D
    rms = impedance_tracking_rms_deg(dt, y2, k0, m, b, k)
    assert rms == pytest.approx(1.5 * math.sqrt(n / (n + 1)), rel=1e-9)
    # a shorter window holds fewer samples: 0.1 s = 5 periods
    rms01 = impedance_tracking_rms_deg(dt, y2, k0, m, b, k, window_s=0.1)
    assert rms01 == pytest.approx(1.5 * math.sqrt(5 / 6), rel=1e-9)
    with pytest.raises(ValueError, match="window_s"):
        impedance_tracking_rms_deg(dt, y2[: k0 + 10], k0, m, b, k)


def test_beats_open_loop_needs_the_margin():
    open_row = {"overshoot_deg": 10.0, "residual_deg": 6.0, "settling_s": 0.8}
    just = {"overshoot_deg": 8.0, "residual_deg": 3.0, "settling_s": 0.64}  # exactly the margin
    assert beats_open_loop(just, open_row) == dict.fromkeys(just, True)
    near = {"overshoot_deg": 8.1, "residual_deg": 3.1, "settling_s": 0.65}  # lower, not enough
    assert beats_open_loop(near, open_row) == dict.fromkeys(near, False)
    # against an open loop with hardly any overshoot, the floor (0.5 deg) counts as beating it
    small = {"overshoot_deg": 0.3, "residual_deg": 0.2, "settling_s": 0.8}
    assert BEAT_FLOORS["overshoot_deg"] == 0.5
    assert beats_open_loop({**just, "overshoot_deg": 0.45}, small)["overshoot_deg"] is True
    assert beats_open_loop({**just, "overshoot_deg": 0.55}, small)["overshoot_deg"] is False
