"""The board's predictive pressure regulator (firmware/softtwin_rig/regulator.cpp, mirrored by
twin.rig.board.regulator) on the twin that ``twin emulate`` runs behind the virtual board
(``--regulator firmware``, the default: the twin steps at its 1 ms physics step, the board polls
after each step with the pressures it just sampled, quantised to 10 Pa).

Checks: a 20 kPa step settles within +-2 kPa (the hold band) by 0.2 s and switches the valve at
most 10 times per second after that. The bound: a limit cycle switches at least twice per
cycle, and a cycle lasts about two dead times plus two fills (2 x 5 ms + 2 x ~5 ms, so >= 60
switches/s); a held chamber needs a top-up only when the body's motion moves its pressure out of
the band, a few times per second. The band regulator it replaced fails both on the same twin
(the control case, so the criteria can fail); sensor noise of 150 Pa does not start a cycle;
and the C++ core, fed the same pressure samples at the same instants, commands the same valves
as the Python mirror at every poll.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_firmware_onboard import ARM, Board, driver_exe  # noqa: F401 (fixture)

from twin.plant import Command, InitialState
from twin.rig.board.core import RigCore, format_sensor_line
from twin.rig.board.emulator import resolve_plant_factory
from twin.rig.board.regulator import EXHAUST, HOLD, INFLATE
from twin.rig.protocol import codec

SP_KPA = 20.0
T0 = 1_000_000


class BandCore(RigCore):
    """The band regulator the board had before (inflate below sp - band, exhaust above sp +
    band, hold inside), re-stated here as the control case."""

    def regulate(self, now: int) -> None:
        band = self.cfg.pressure_band_dapa
        for i in range(6):
            sp, p = self.setpoints[i], self.pressures[i]
            if not self.has_sensor(i) or sp <= 0:
                self.valves[i] = EXHAUST
            else:
                self.valves[i] = INFLATE if p < sp - band else EXHAUST if p > sp + band else HOLD


def step_response(core_cls=RigCore, noise_pa: float = 0.0, ms: int = 600, record=None):
    """True chamber-0 pressure [Pa] and its valve state every 1 ms after a 20 kPa
    SET_PRESSURES; ``record`` gets (t_us, measured dapa) of every poll."""
    rng = np.random.default_rng(3)
    plant = resolve_plant_factory("twin", regulator="firmware")()
    plant.reset(InitialState(settle_s=0.0))
    t = T0
    core = core_cls(codec.caps_v2(pressure_fitted=0x3F), t, lambda b: None)
    seq = [0]

    def send(msg: codec.Message) -> None:
        core.on_host_bytes(codec.encode_frame(msg, seq[0]), t)
        seq[0] += 1

    core.on_sensor_bytes(format_sensor_line(0.0, 0.0), t)
    send(codec.Arm())
    sp = (round(SP_KPA * 100), 0, 0, 0, 0, 0)
    send(codec.SetPressures(sp))
    ps, vs = [], []
    try:
        for k in range(ms):
            plant.write(Command.valves(list(core.valves)))
            plant.advance()
            m = plant.read()
            t += 1000
            for i, p in enumerate(m.pressure_pa):
                core.set_pressure_dapa(i, round((p + rng.normal(0.0, noise_pa)) / 10.0))
            if record is not None:
                record.append((t, core.pressures[0]))
            if k % 20 == 19:  # the host's period: a sensor sample and the setpoint again
                line = format_sensor_line(math.degrees(m.angle_rad), math.degrees(m.direction_rad))
                core.on_sensor_bytes(line, t)
                send(codec.SetPressures(sp))
            core.poll(t)
            assert core.state == codec.RigState.ARMED
            ps.append(m.pressure_pa[0])
            vs.append(core.valves[0])
    finally:
        plant.close()
    return np.array(ps), np.array(vs)


def settle_figures(ps: np.ndarray, vs: np.ndarray) -> tuple[float, float]:
    """(largest |p - setpoint| [kPa], valve switches per second), both after 0.2 s."""
    late_p, late_v = ps[200:], vs[200:]
    switches = np.count_nonzero(late_v[1:] != late_v[:-1]) / (len(late_v) * 1e-3)
    return float(np.max(np.abs(late_p / 1e3 - SP_KPA))), float(switches)


def test_a_20_kpa_step_settles_without_a_limit_cycle() -> None:
    ps, vs = step_response()
    err, rate = settle_figures(ps, vs)
    print(f"predictive: |p - sp| <= {err:.2f} kPa after 0.2 s, {rate:.1f} switches/s")
    assert ps[10] > 15e3  # it gets there (the twin fills ~5 kPa per ms)
    assert err <= 2.0 and rate <= 10.0


def test_the_band_regulator_limit_cycles_on_the_same_twin() -> None:
    ps, vs = step_response(BandCore)
    err, rate = settle_figures(ps, vs)
    print(f"band: |p - sp| up to {err:.2f} kPa after 0.2 s, {rate:.1f} switches/s")
    assert err > 5.0 and rate > 30.0


def test_sensor_noise_does_not_start_a_cycle() -> None:
    ps, vs = step_response(noise_pa=150.0)
    err, rate = settle_figures(ps, vs)
    assert err <= 2.5 and rate <= 10.0  # the band is 13 sigma of the noise


def test_cpp_core_regulates_as_the_python_mirror(driver_exe) -> None:  # noqa: F811
    record: list[tuple[int, int]] = []
    _, vs = step_response(record=record, ms=300)
    b = Board(driver_exe, pressure_fitted=0x3F)
    try:
        b.sensor(T0, 0.0)
        b.send(T0, ARM)
        b.send(T0, 0x06, codec.SetPressures((round(SP_KPA * 100), 0, 0, 0, 0, 0)).body())
        same = 0
        for k, (t, dapa) in enumerate(record):
            b.pressure(t, 0, dapa)
            if k % 20 == 19:
                b.sensor(t, 0.0)
                b.send(t, 0x06, codec.SetPressures((round(SP_KPA * 100), 0, 0, 0, 0, 0)).body())
            b.poll(t)
            same += b.valves[0] == str(vs[k])
        assert b.state == 1
        assert same == len(record)
    finally:
        b.close()


@pytest.mark.parametrize("state", [INFLATE, EXHAUST])
def test_valve_model_closed_form(state: int) -> None:
    from twin.rig.board.regulator import RegulatorConfig, valve_delta_dapa

    c = RegulatorConfig()
    # x / (1 + x / 2) of the gap, x = dt / tau: inflate from 10 kPa over 5 ms toward 40 kPa
    # with tau 5 ms: 3000 * 1 / 1.5 = 2000; exhaust 12 kPa over 3 ms, tau 6 ms: 1200 * 0.5 / 1.25
    want = 2000 if state == INFLATE else -480
    args = (1000, 5000) if state == INFLATE else (1200, 3000)
    assert valve_delta_dapa(c, state, *args) == want
