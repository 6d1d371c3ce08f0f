"""Valves and chamber gas against the ISO 6358 formulas and closed-form solutions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.physics.config import PneumaticsConfig
from twin.physics.pneumatics import R_AIR, RHO0, Pneumatics, iso6358_mass_flow, regulator_decision
from twin.plant import ValveState

I, H, E = int(ValveState.INFLATE), int(ValveState.HOLD), int(ValveState.EXHAUST)
AREA = 5e-5


def test_flow_is_choked_below_b_continuous_at_b_and_zero_at_equal_pressure():
    c, b = 3e-9, 0.3
    q_choked = c * RHO0 * 2e5
    assert iso6358_mass_flow(2e5, 0.1e5, c, b) == pytest.approx(q_choked, rel=1e-12)
    assert iso6358_mass_flow(2e5, 0.29e5 * 2, c, b) == pytest.approx(q_choked, rel=1e-12)
    below, above = (
        iso6358_mass_flow(2e5, 2e5 * b * (1 - 1e-9), c, b),
        iso6358_mass_flow(2e5, 2e5 * b * (1 + 1e-9), c, b),
    )
    assert above == pytest.approx(below, rel=1e-6)
    # laminar branch: continuous at r = 0.999 and linear down to 0 at r = 1
    r = 0.999
    assert iso6358_mass_flow(1e5, r * 1e5 * (1 + 1e-12), c, b) == pytest.approx(
        iso6358_mass_flow(1e5, r * 1e5, c, b), rel=1e-6
    )
    assert iso6358_mass_flow(1e5, 1e5, c, b) == 0.0
    assert iso6358_mass_flow(1e5, 0.9995e5, c, b) == pytest.approx(
        0.5 * iso6358_mass_flow(1e5, r * 1e5, c, b), rel=1e-9
    )


def _chamber(cfg=None, p_gauge=0.0, valve=E):
    pn = Pneumatics(cfg or PneumaticsConfig(valve_delay_s=0.0), AREA)
    pn.reset([p_gauge] + [0.0] * 5, pn.volumes_from_lengths([0.1] * 6), [valve] + [E] * 5)
    return pn


def test_choked_exhaust_of_a_fixed_volume_is_exponential():
    # while choked, dp/dt = -(n R T / V) C rho0 p: p(t) = p0 exp(-t / tau)
    cfg = PneumaticsConfig(valve_delay_s=0.0, supply_pressure_pa=400e3)
    pn = _chamber(cfg, p_gauge=350e3, valve=E)
    v = pn.volume[0]
    rate = (
        cfg.polytropic_index
        * R_AIR
        * cfg.gas_temperature_k
        * cfg.exhaust_conductance_m3_s_pa
        * RHO0
        / v
    )
    h, t = 1e-5, 0.0
    p0 = pn.p_abs[0]
    while pn.p_abs[0] > cfg.atmosphere_pa / cfg.critical_pressure_ratio * 1.05:
        pn.step(h, [0.1] * 6)
        t += h
    assert pn.p_abs[0] == pytest.approx(p0 * math.exp(-rate * t), rel=2e-3)


def test_inflate_reaches_supply_exhaust_reaches_atmosphere_and_never_beyond():
    cfg = PneumaticsConfig()
    pn = _chamber(cfg)
    pn.command_valves([I] + [E] * 5)
    for _ in range(2000):
        pn.step(1e-3, [0.1] * 6)
        assert cfg.atmosphere_pa <= pn.p_abs[0] <= cfg.atmosphere_pa + cfg.supply_pressure_pa
    assert pn.gauge()[0] == pytest.approx(cfg.supply_pressure_pa, rel=1e-3)
    pn.command_valves([E] * 6)
    for _ in range(2000):
        pn.step(1e-3, [0.1] * 6)
    assert pn.gauge()[0] == pytest.approx(0.0, abs=1.0)


def test_random_commands_and_volume_swings_keep_pressures_in_bounds():
    rng = np.random.default_rng(7)
    cfg = PneumaticsConfig()
    pn = _chamber(cfg)
    for k in range(5000):
        if k % 20 == 0:
            pn.command_valves(rng.choice([I, H, E], size=6).tolist())
        lengths = 0.1 + 0.03 * np.sin(0.01 * k + np.arange(6))
        pn.step(1e-3, lengths)
        p = np.asarray(pn.p_abs)
        assert np.all(p >= cfg.atmosphere_pa) and np.all(
            p <= cfg.atmosphere_pa + cfg.supply_pressure_pa
        )


def test_hold_follows_the_polytropic_law_as_the_chamber_stretches():
    cfg = PneumaticsConfig(valve_delay_s=0.0)
    pn = _chamber(cfg, p_gauge=30e3, valve=H)
    v0, p0 = pn.volume[0], pn.p_abs[0]
    pn.step(1e-3, [0.11] + [0.1] * 5)
    v1 = pn.volume[0]
    assert pn.p_abs[0] == pytest.approx(p0 * (v0 / v1) ** cfg.polytropic_index, rel=1e-12)


def test_valve_switches_after_the_delay():
    cfg = PneumaticsConfig(valve_delay_s=0.010)
    pn = _chamber(cfg)
    pn.command_valves([I] + [E] * 5)
    for _ in range(9):
        pn.step(1e-3, [0.1] * 6)
    assert pn.valve[0] == E and pn.gauge()[0] == 0.0
    pn.step(1e-3, [0.1] * 6)
    assert pn.valve[0] == I


def test_pressure_regulator_holds_the_setpoint_within_its_band():
    cfg = PneumaticsConfig()
    pn = _chamber(cfg)
    pn.command_pressures([25e3] + [0.0] * 5)
    trace = []
    for _ in range(1500):
        pn.step(1e-3, [0.1] * 6)
        trace.append(pn.gauge()[0])
    trace = np.asarray(trace)
    # it closes on the setpoint predicted one valve delay ahead: no overshoot beyond the band
    assert trace.max() < 25e3 + cfg.regulator_band_pa
    assert np.all(np.abs(trace[-500:] - 25e3) <= cfg.regulator_band_pa)
    pn.command_pressures([0.0] * 6)
    for _ in range(500):
        pn.step(1e-3, [0.1] * 6)
    assert pn.gauge()[0] == 0.0 and pn.quiescent()


@pytest.mark.parametrize("delay", [0.002, 0.005, 0.010])
def test_regulator_reaches_setpoints_quickly_without_overshoot_whatever_the_delay(delay):
    cfg = PneumaticsConfig(valve_delay_s=delay)
    pn = _chamber(cfg)
    band = cfg.regulator_band_pa
    for sp in (30e3, 10e3, 12e3, 35e3, 5e3):  # up, down, a step smaller than one delay's flow
        pn.command_pressures([sp] + [0.0] * 5)
        start = pn.gauge()[0]
        trace = []
        for _ in range(60):
            pn.step(1e-3, [0.1] * 6)
            trace.append(pn.gauge()[0])
        trace = np.asarray(trace)
        assert np.all(np.abs(trace[-20:] - sp) <= band), (sp, trace[-20:])
        if sp > start:
            assert trace.max() <= sp + band
        else:
            assert trace.min() >= sp - band


def test_regulator_switches_within_a_step_where_the_setpoint_is_crossed():
    h, band = 1e-3, 500.0
    # inflating at 2 kPa/ms, predicted 1 kPa short of the setpoint: close in 0.5 ms
    state, tau = regulator_decision(120e3, 119e3, I, 2e6, h, band)
    assert state == H and tau == pytest.approx(0.5e-3)
    assert regulator_decision(120e3, 117e3, I, 2e6, h, band) == (0, 0.0)  # keep inflating
    assert regulator_decision(120e3, 121e3, E, -2e6, h, band) == (H, pytest.approx(0.5e-3))
    assert regulator_decision(120e3, 119e3, H, 0.0, h, band) == (I, 0.0)
    assert regulator_decision(120e3, 119.8e3, H, 0.0, h, band) == (0, 0.0)  # inside the band


def test_pressure_mode_stays_within_atmosphere_and_supply_with_moving_chambers():
    rng = np.random.default_rng(3)
    cfg = PneumaticsConfig()
    pn = _chamber(cfg)
    for k in range(3000):
        if k % 7 == 0:
            pn.command_pressures(rng.uniform(-10e3, 60e3, size=6).tolist())
        lengths = 0.1 + 0.02 * np.sin(0.02 * k + np.arange(6))
        pn.advance(2e-4, 5, lengths, lengths)
        p = np.asarray(pn.p_abs)
        assert np.all(p >= cfg.atmosphere_pa) and np.all(
            p <= cfg.atmosphere_pa + cfg.supply_pressure_pa
        )
