"""A board-actuated twin reaches its held chamber as the rig does (``pneumatics.board_hold_ramp_s``,
``twin.physics.board_regulator.held_by_board``): from exhaust, the setpoint ramped one control
period at a time, then held ``settle_s`` by the board's regulator. Before this the twin started
held exactly at its setpoint and at rest, while through the firmware a valve slower than the
board's assumed dead time (a worn robot: valve delay +60 %) held the chamber in a limit cycle
(28-38 kPa around 33, the body moving at the release): the release the twin compared with was not
the rig's. Checked against the procedure spelled out by hand, against the regulator's guarantee on
the nominal valve, and against the firmware image in simavr on the slow valve."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from twin.physics.config import TwinConfig
from twin.physics.twin_plant import TwinPlant
from twin.plant import Command, InitialState

ROOT = Path(__file__).resolve().parents[1]
IMAGE = ROOT / "firmware" / "build" / "softtwin_rig_sensors.elf"
HELD = (33e3, 0.0, 0.0, 0.0, 0.0, 0.0)
_B = TwinConfig().body
# worn 2 of docs/control.md: E -10 %, plate +40 %, valve delay +60 % (8 ms against the 5 ms the
# board's regulator assumes); the slow valve alone, or with the heavier plate, still settles
SLOW_VALVE = {"pneumatics.valve_delay_s": 0.008, "body.plate_mass_kg": 1.4 * _B.plate_mass_kg,
              "body.youngs_modulus_pa": 0.9 * _B.youngs_modulus_pa}  # fmt: skip
BOARD = {"pneumatics.actuation": "board"}


def hold_series(over: dict, n: int = 25) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    """(t [s], chamber-0 pressure [kPa], angle [deg], valve states) of ``n`` periods held
    after ``reset`` with chamber 0 at 33 kPa."""
    plant = TwinPlant(TwinConfig().with_overrides({**BOARD, **over}))
    m = plant.reset(InitialState(HELD, 1.0))
    t, p, a, v = [m.t_s], [m.pressure_pa[0]], [m.angle_rad], [int(m.valve_state[0])]
    for _ in range(n):
        plant.write(Command.pressures(HELD))
        plant.advance()
        m = plant.read()
        t.append(m.t_s)
        p.append(m.pressure_pa[0])
        a.append(m.angle_rad)
        v.append(int(m.valve_state[0]))
    plant.close()
    return np.array(t), np.array(p) / 1e3, np.degrees(a), v


def test_reset_is_the_rigs_ramp_and_hold_and_the_clock_starts_at_zero() -> None:
    t, p, a, _ = hold_series(SLOW_VALVE)
    # the same by hand: a twin that starts held at rest (ramp 0), exhausted, then the rig's
    # 25 ramp periods (33 kPa k / 25) and 50 held periods (settle_s = 1.0 s), then the 25 above
    no_ramp = {**BOARD, **SLOW_VALVE, "pneumatics.board_hold_ramp_s": 0.0}
    plant = TwinPlant(TwinConfig().with_overrides(no_ramp))
    plant.reset(InitialState((0.0,) * 6, 1.0))
    ref_p, ref_a = [], []
    for k in range(1, 25 + 50 + 25 + 1):
        plant.write(Command.pressures([HELD[0] * min(k, 25) / 25, 0, 0, 0, 0, 0]))
        plant.advance()
        if k >= 75:
            ref_p.append(plant.read().pressure_pa[0] / 1e3)
            ref_a.append(np.degrees(plant.read().angle_rad))
    plant.close()
    np.testing.assert_allclose(p, ref_p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a, ref_a, rtol=0, atol=1e-9)
    np.testing.assert_allclose(t, 0.02 * np.arange(26), rtol=0, atol=1e-12)


def test_a_slow_valve_holds_in_a_limit_cycle_the_nominal_one_does_not() -> None:
    _, p_slow, a_slow, _ = hold_series(SLOW_VALVE)
    _, p_nom, _, _ = hold_series({})
    _, p_rest, a_rest, _ = hold_series({**SLOW_VALVE, "pneumatics.board_hold_ramp_s": 0.0})
    print(f"worn 2: {p_slow.min():.2f}..{p_slow.max():.2f} kPa, {a_slow.min():.2f}.."
          f"{a_slow.max():.2f} deg; nominal {p_nom.min():.2f}..{p_nom.max():.2f} kPa")  # fmt: skip
    # nominal valve: the trim (0.25 kPa), one tick of flow at 33 kPa ((40 - 33) kPa x 0.5 /
    # 5.25 ms = 0.67 kPa) and the sensor's count (0.12 kPa)
    assert np.abs(p_nom - 33.0).max() <= 0.25 + 0.67 + 0.12
    # worn 2: pulses of the 8 ms valve land beyond the board's prediction (5 ms) while the
    # softer, heavier body moves the chamber's volume: it leaves the 2 kPa band and never settles
    assert p_slow.max() - p_slow.min() > 2 * 2.0
    assert a_slow.max() - a_slow.min() > 0.3  # the body moves with it
    # ramp 0: held at the setpoint and at rest (the twin before; not what the rig does)
    # (the closed chamber breathes with the settled body's last micro-motion: 0.06 Pa)
    np.testing.assert_allclose(p_rest, 33.0, rtol=0, atol=1e-3)
    assert a_rest.max() - a_rest.min() < 1e-3


@pytest.mark.skipif(  # the firmware in simavr, unpaced: ~4 s
    not IMAGE.exists() or shutil.which("cc") is None, reason="firmware not built (build.sh)"
)
def test_the_firmware_holds_the_slow_valve_in_the_same_limit_cycle() -> None:
    from twin.rig.board.emulator import EmulatorConfig, open_pty
    from twin.rig.board.firmware_emulator import FirmwareRig
    from twin.rig.protocol import codec

    cfg = TwinConfig().with_overrides({**SLOW_VALVE, "sim.physics_dt_s": 5e-4,
                                       "sim.control_period_s": 5e-4})  # fmt: skip
    plant = TwinPlant(cfg)
    master, slave, _ = open_pty()
    os.set_blocking(slave, False)
    rig = FirmwareRig(plant, EmulatorConfig(), master, IMAGE, pace=False, say=lambda s: None)
    plant.reset(InitialState(settle_s=0.0))
    per, seq, ps = 40, 0, []  # a host period of 20 ms in 0.5 ms board steps
    try:
        for k in range(round(2.2 / rig.dt)):
            if k % per == 0 and k >= 2 * per:  # ARM (a sample has come), the ramp, the hold
                j = k // per - 2
                msg: codec.Message = codec.Arm() if j == 0 else codec.SetPressures(
                    (round(3300 * min(j, 25) / 25), 0, 0, 0, 0, 0))  # fmt: skip
                os.write(slave, codec.encode_frame(msg, seq))
                seq += 1
            try:
                os.read(slave, 4096)
            except BlockingIOError:
                pass
            rig.step()
            if k >= round(1.7 / rig.dt):  # the last 0.5 s of the hold
                ps.append(plant.read().pressure_pa[0] / 1e3)
    finally:
        rig.close()
        plant.close()
        os.close(master)
        os.close(slave)
    fw = np.array(ps)
    _, tw, _, _ = hold_series(SLOW_VALVE)
    print(f"firmware {fw.min():.2f}..{fw.max():.2f} kPa (mean {fw.mean():.2f}); twin"
          f" {tw.min():.2f}..{tw.max():.2f} (mean {tw.mean():.2f})")  # fmt: skip
    # both leave the band in a limit cycle of about the same span and mean (the phase is not
    # the same: the firmware's ticks and ADC scan sit elsewhere within each step)
    assert fw.max() - fw.min() > 2 * 2.0
    assert abs((fw.max() - fw.min()) - (tw.max() - tw.min())) <= 3.0
    assert abs(fw.mean() - tw.mean()) <= 1.5
