"""Valves and chamber gas against ISO 6358 by hand, the polytropic law and mass conservation.

The expected numbers are computed here from the formulas with their constants written out
(R = 287.05 J/(kg K), rho0 = 1.185 kg/m^3, T = 293.15 K, b = 0.3, n = 1.2), not from the code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.physics.config import PneumaticsConfig
from twin.physics.pneumatics import Gas, Pneumatics, iso6358_mass_flow
from twin.plant import ValveState

I, H, E = int(ValveState.INFLATE), int(ValveState.HOLD), int(ValveState.EXHAUST)
AREA = 5e-5  # chamber area [m^2]
L = 0.1  # chamber length [m]
DEAD = 5e-6  # the config's dead volume [m^3]
P_ATM = 101325.0


def _volume(dl: float) -> float:
    """Chamber volume [m^3] written out: area * (length + elongation) + dead volume."""
    return AREA * (L + dl) + DEAD


def _chamber(cfg=None, p_gauge=0.0, valve=E, h=1e-3):
    pn = Pneumatics(cfg or PneumaticsConfig(valve_delay_s=0.0), [AREA] * 6, L)
    # tendon lengths are measured from a reference of 0.3 m: elongation = length - 0.3
    pn.reset([p_gauge] + [0.0] * 5, [0.3] * 6, [0.3] * 6, [valve] + [E] * 5, h)
    return pn


def _lengths(dl0: float) -> list[float]:
    return [0.3 + dl0] + [0.3] * 5


def test_iso6358_subsonic_inflow_at_the_40_kpa_supply_by_hand():
    # supply 141325 Pa abs into a chamber at atmosphere: r = 101325 / 141325 = 0.716964 > b
    r = 101325.0 / 141325.0
    x = (r - 0.3) / (1.0 - 0.3)
    q = 4e-9 * 1.185 * 141325.0 * math.sqrt(1.0 - x * x)
    assert q == pytest.approx(5.380709e-4, rel=1e-6)  # the hand value, kg/s
    assert iso6358_mass_flow(141325.0, 101325.0, 4e-9, 0.3) == pytest.approx(q, rel=1e-12)
    gas = Gas(PneumaticsConfig())
    assert gas.inflow(I, P_ATM) == pytest.approx(q, rel=1e-12)


def test_iso6358_subsonic_exhaust_at_the_chamber_temperature_by_hand():
    # chamber at 20 kPa gauge on the polytrope: T = 293.15 (121325 / 101325)^(0.2 / 1.2)
    t_ch = 293.15 * (121325.0 / 101325.0) ** (0.2 / 1.2)
    assert t_ch == pytest.approx(302.0848, rel=1e-6)
    r = 101325.0 / 121325.0
    x = (r - 0.3) / 0.7
    q = 3e-9 * 1.185 * 121325.0 * math.sqrt(293.15 / t_ch) * math.sqrt(1.0 - x * x)
    assert q == pytest.approx(2.738878e-4, rel=1e-6)
    gas = Gas(PneumaticsConfig())
    assert gas.inflow(E, 121325.0) == pytest.approx(-q, rel=1e-12)


def test_iso6358_choked_and_laminar_branches_by_hand():
    # 400 kPa abs into the atmosphere: r = 0.253 < b, choked: q = C rho0 p_up
    assert iso6358_mass_flow(400e3, 101325.0, 3e-9, 0.3) == pytest.approx(1.422e-3, rel=1e-12)
    # r = 0.9995: the laminar branch, linear between r = 0.999 and 1
    x = (0.999 - 0.3) / 0.7
    q_lam = 3e-9 * 1.185 * 1e5 * math.sqrt(1.0 - x * x) * 0.5
    assert iso6358_mass_flow(1e5, 0.9995e5, 3e-9, 0.3) == pytest.approx(q_lam, rel=1e-9)
    assert iso6358_mass_flow(1e5, 1e5, 3e-9, 0.3) == 0.0


def test_sealed_chamber_follows_p_v_to_the_n_and_leaves_the_supply_range():
    # 35 kPa held; the body shortens the chamber by 8 mm: p = p0 (V0 / V1)^1.2, above supply
    pn = _chamber(PneumaticsConfig(), p_gauge=35e3, valve=H)
    p0 = P_ATM + 35e3
    for k in range(1, 201):
        dl = -0.008 * k / 200
        pn.step(_lengths(dl))
        expected = p0 * (_volume(0.0) / _volume(dl)) ** 1.2
        assert pn.p_abs[0] == pytest.approx(expected, rel=1e-12)
    assert pn.gauge()[0] > 40e3  # beyond the 40 kPa supply: nothing clamps a sealed chamber
    # stretched instead: below the 35 kPa it was sealed at, and with the volume back, p0 again
    for dl in np.linspace(-0.008, 0.02, 50):
        pn.step(_lengths(float(dl)))
    assert pn.p_abs[0] == pytest.approx(p0 * (_volume(0.0) / _volume(0.02)) ** 1.2, rel=1e-12)
    pn.step(_lengths(0.0))
    assert pn.p_abs[0] == pytest.approx(p0, rel=1e-12)


def test_a_compliant_sealed_chamber_keeps_p_times_its_gas_volume_to_the_n():
    # wall compliance C: gas volume V_g + C (p - p_atm); sealed, p (V_g + C (p - p_atm))^1.2
    # stays constant as the body changes V_g, and the pressure rises less than with rigid walls
    c = 3e-11  # [m^3/Pa]: +10% volume at 35 kPa
    pn = _chamber(PneumaticsConfig(wall_compliance_m3_pa=c), p_gauge=35e3, valve=H)
    p0 = P_ATM + 35e3
    inv0 = p0 * (_volume(0.0) + c * 35e3) ** 1.2
    for k in range(1, 101):
        dl = -0.008 * k / 100
        pn.step(_lengths(dl))
        p = pn.p_abs[0]
        assert p * (_volume(dl) + c * (p - P_ATM)) ** 1.2 == pytest.approx(inv0, rel=1e-12)
    rigid = p0 * (_volume(0.0) / _volume(-0.008)) ** 1.2
    assert P_ATM + 35e3 < pn.p_abs[0] < rigid


def test_gas_mass_changes_only_through_the_valves():
    # m = p V / (R T) with the polytropic temperature T = T0 (p / p_atm)^((n-1)/n), i.e.
    # m = rho_atm V (p / p_atm)^(1/n): its change over a run equals the gas let in through the
    # valves, whatever the volumes do in between
    rng = np.random.default_rng(11)
    cfg = PneumaticsConfig()
    pn = _chamber(cfg)
    rho_atm = P_ATM / (287.05 * 293.15)

    def mass(i):
        return rho_atm * pn.volume[i] * (pn.p_abs[i] / P_ATM) ** (1 / 1.2)

    m0 = [mass(i) for i in range(6)]
    for k in range(4000):
        if k % 20 == 0:
            if rng.random() < 0.5:
                pn.command_valves(rng.choice([I, H, E], size=6).tolist())
            else:
                pn.command_pressures(rng.uniform(0.0, 40e3, size=6).tolist())
        pn.step((0.3 + 0.004 * np.sin(0.013 * k + np.arange(6))).tolist())
    for i in range(6):
        assert mass(i) - m0[i] == pytest.approx(pn.valve_mass[i], rel=1e-6, abs=1e-6 * m0[i])
    assert max(abs(v) for v in pn.valve_mass) > 0.2 * m0[0]  # the valves did move gas


def test_inflate_approaches_the_supply_and_a_fast_shrink_overshoots_it_then_flows_back():
    cfg = PneumaticsConfig()
    pn = _chamber(cfg)
    pn.command_valves([I] + [E] * 5)
    for _ in range(300):
        pn.step(_lengths(0.0))
    assert pn.gauge()[0] == pytest.approx(40e3, abs=1.0)
    pn.step(_lengths(-0.005))  # compressed in one step with the supply valve open
    assert pn.gauge()[0] > 40e3
    for _ in range(300):
        pn.step(_lengths(-0.005))
    assert pn.gauge()[0] == pytest.approx(40e3, abs=1.0)  # flowed back into the supply


def test_valve_switches_after_the_delay():
    pn = _chamber(PneumaticsConfig(valve_delay_s=0.010))
    pn.command_valves([I] + [E] * 5)
    for _ in range(9):
        pn.step(_lengths(0.0))
    assert pn.valve[0] == E and pn.gauge()[0] == 0.0
    pn.step(_lengths(0.0))
    assert pn.valve[0] == I


@pytest.mark.parametrize("h", [1e-3, 2e-4])
@pytest.mark.parametrize("delay", [0.002, 0.005, 0.010])
def test_regulator_reaches_setpoints_without_overshoot_whatever_the_delay(delay, h):
    cfg = PneumaticsConfig(valve_delay_s=delay)
    pn = _chamber(cfg, h=h)
    band = cfg.regulator_band_pa
    n = round(0.06 / h)
    for sp in (30e3, 10e3, 12e3, 35e3, 5e3):  # up, down, a step smaller than one delay's flow
        pn.command_pressures([sp] + [0.0] * 5)
        start = pn.gauge()[0]
        trace = []
        for _ in range(n):
            pn.step(_lengths(0.0))
            trace.append(pn.gauge()[0])
        trace = np.asarray(trace)
        # a closed valve stays closed within the band: it ends within it, and on the way it
        # never passes the setpoint by more than 2% of the band
        assert np.all(np.abs(trace[-n // 3 :] - sp) <= band), (sp, trace[-5:])
        if sp > start:
            assert trace.max() <= sp + 0.02 * band
        else:
            assert trace.min() >= sp - 0.02 * band


def test_regulator_vents_a_setpoint_at_atmosphere():
    pn = _chamber(PneumaticsConfig(), p_gauge=20e3, valve=H)
    pn.command_pressures([0.0] * 6)
    for _ in range(300):
        pn.step(_lengths(0.0))
    assert pn.valve[0] == E and pn.gauge()[0] == pytest.approx(0.0, abs=1e-6)
