"""PID with deadband (controllers.pid): hand-computed sequences, the rules, anti-windup."""

from __future__ import annotations

import math

import pytest

from controllers.base import MeasurementError, NotResetError, ParameterError
from controllers.pid import PidController, PidParams

DT = 0.02
THETAS = [0.10, 0.08, 0.05, 0.03, 0.03, 0.06]
# by hand, e = 0 - theta, e(-1) = -0.10, k1 = 2, k2 = 5, Ts = 0.02:
#   k  e      de     sum e Ts   sigma = de + 2 e + 5 sum
#   0  -0.10  0.0    -0.0020    -0.210
#   1  -0.08  1.0    -0.0036     0.822
#   2  -0.05  1.5    -0.0046     1.377
#   3  -0.03  1.0    -0.0052     0.914
#   4  -0.03  0.0    -0.0058    -0.089
#   5  -0.06  -1.5   -0.0070    -1.655
SIGMA = [-0.210, 0.822, 1.377, 0.914, -0.089, -1.655]


def make(**kw) -> PidController:
    p = {"dt": DT, "k1": 2.0, "k2": 5.0, "gain_pa_per_rad_s": 1000.0, "epsilon_rad_s": 0.5}
    p.update(kw)
    c = PidController(PidParams(**p))
    c.reset(THETAS[0], theta_ref_rad=0.0)
    return c


def run(c: PidController, thetas=THETAS) -> tuple[list[float], list[float]]:
    u, sig = [], []
    for th in thetas:
        u.append(c.step(th, 0.0))
        sig.append(c.signals()["sigma"])
    return u, sig


def test_hand_computed_sequence_brake_only() -> None:
    u, sig = run(make(anti_windup=False))
    assert sig == pytest.approx(SIGMA, rel=1e-12, abs=1e-12)
    # deadband (|sigma| <= 0.5) at k = 0, 4; brake-only zero at k = 5
    assert u == pytest.approx([0.0, 822.0, 1377.0, 914.0, 0.0, 0.0], rel=1e-12, abs=1e-9)


def test_without_brake_only_rule_negative_sigma_commands_opposite_chamber() -> None:
    u, _ = run(make(anti_windup=False, brake_only=False))
    assert u == pytest.approx([0.0, 822.0, 1377.0, 914.0, 0.0, -1655.0], rel=1e-12, abs=1e-9)
    u, _ = run(make(anti_windup=False, brake_only=False, allow_negative=False))
    assert u[5] == 0.0


def test_deadband_width_and_clipping() -> None:
    u, _ = run(make(anti_windup=False, epsilon_rad_s=0.9))
    assert u == pytest.approx([0.0, 0.0, 1377.0, 914.0, 0.0, 0.0], rel=1e-12, abs=1e-9)
    u, _ = run(make(anti_windup=False, gain_pa_per_rad_s=1e5, p_max_pa=60e3))
    assert u == pytest.approx([0.0, 60e3, 60e3, 60e3, 0.0, 0.0], rel=1e-12)


def test_sign_convention_fast_return_brakes() -> None:
    c = PidController(PidParams(dt=DT, k1=1.0, k2=0.5, gain_pa_per_rad_s=1e4))
    c.reset(0.30, theta_ref_rad=0.0)
    c.step(0.30, 0.0)
    u = c.step(0.25, 0.0)  # returning toward 0 at 2.5 rad/s
    assert c.signals()["sigma"] > 0 and u > 0
    assert c.signals()["e"] == pytest.approx(-0.25)


def test_anti_windup_freezes_integral_in_saturation() -> None:
    kw = {"dt": DT, "k1": 2.0, "k2": 40.0, "gain_pa_per_rad_s": 1.5e5, "brake_only": False}
    aw, free = PidController(PidParams(**kw)), PidController(PidParams(**kw, anti_windup=False))
    thetas = [-0.1] * 40 + [0.02] * 3
    out = {}
    for name, c in (("aw", aw), ("free", free)):
        c.reset(-0.1, theta_ref_rad=0.0)
        ints, us = [], []
        for th in thetas:
            us.append(c.step(th, 0.0))
            ints.append(c.signals()["integral"])
        out[name] = (ints, us)
    # e = 0.1: sigma = 0.2 + 40 sum -> u_raw = 42, 54, then 66 kPa > 60 kPa at k = 2: frozen
    ints_aw, us_aw = out["aw"]
    assert ints_aw[:40] == pytest.approx([0.002] + [0.004] * 39, rel=1e-12)
    assert out["free"][0][39] == pytest.approx(0.002 * 40, rel=1e-12)
    # k = 40: e = -0.02 with a derivative kick to -60 kPa (integration frozen again, pushing down);
    # k = 41: sum = 0.004 - 0.0004, sigma = -0.04 + 40 * 0.0036 = 0.104 -> 15.6 kPa, while the
    # wound-up integral (0.0792) keeps the other one saturated
    assert us_aw[40] == -60e3 and out["free"][1][40] == -60e3
    assert us_aw[41] == pytest.approx(15.6e3, rel=1e-9)
    assert out["free"][1][41] == 60e3


def test_bad_inputs_and_params() -> None:
    with pytest.raises(ParameterError, match=r"k1 = -1\.0 1/s; allowed"):
        PidParams(dt=DT, k1=-1.0, k2=0.0, gain_pa_per_rad_s=1.0)
    with pytest.raises(ParameterError, match=r"dt = 0\.0 s; allowed: \(0\.0, inf\)"):
        PidParams(dt=0.0, k1=1.0, k2=0.0, gain_pa_per_rad_s=1.0)
    c = PidController(PidParams(dt=DT, k1=1.0, k2=0.0, gain_pa_per_rad_s=1.0))
    with pytest.raises(NotResetError):
        c.step(0.0, 0.0)
    c.reset(0.0)
    for th in (math.nan, -math.inf, 1.6):
        with pytest.raises(MeasurementError, match="theta_rad"):
            c.step(th, 0.0)
    with pytest.raises(MeasurementError, match="theta_ref_next_rad = nan"):
        c.step(0.0, math.nan)
