"""``pneumatics.actuation = "board"``: the twin actuates as the rig board does (the regulator
mirror twin/physics/board_regulator.py at the board's tick on its ADC samples, the sensor line's
UART time on the angle), checked against the built firmware image in simavr (the FirmwareRig of
``twin emulate --firmware``, stepped in board time without pacing, host frames written to its
pty at fixed board instants) on the same command sequence; and a held chamber against what the
regulator guarantees (trimmed to within its trim plus one tick of flow, no limit cycle)."""

from __future__ import annotations

import itertools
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
PERIOD = 0.02
# setpoints of chamber 0 [kPa] from each time [s]: inflate, a smaller hold, release
SCHEDULE = [(0.06, 33.0), (1.0, 20.0), (1.6, 0.0)]
END_S = 2.2


def setpoint_kpa(t: float) -> float:
    sp = 0.0
    for t0, v in SCHEDULE:
        if t >= t0 - 1e-9:
            sp = v
    return sp


def board_twin_series() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, chamber-0 pressure [kPa], angle [deg]) every period of the board-actuated twin."""
    plant = TwinPlant(TwinConfig().with_overrides({"pneumatics.actuation": "board"}))
    plant.reset(InitialState(settle_s=0.0))
    ts, ps, angs = [], [], []
    for k in range(round(END_S / PERIOD)):
        t = k * PERIOD
        plant.write(Command.pressures([setpoint_kpa(t) * 1e3, 0, 0, 0, 0, 0]))
        plant.advance()
        m = plant.read()
        ts.append(m.t_s)
        ps.append(m.pressure_pa[0] / 1e3)
        angs.append(np.degrees(m.angle_rad))
    plant.close()
    return np.array(ts), np.array(ps), np.array(angs)


def firmware_series() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same from the firmware in simavr: the plant's pressure and angle every 0.5 ms."""
    from twin.rig.board.emulator import EmulatorConfig, open_pty, resolve_plant_factory
    from twin.rig.board.firmware_emulator import FirmwareRig
    from twin.rig.protocol import codec

    plant = resolve_plant_factory("twin", None, board_tick=True)()
    master, slave, _ = open_pty()
    os.set_blocking(slave, False)
    rig = FirmwareRig(plant, EmulatorConfig(), master, IMAGE, pace=False, say=lambda s: None)
    plant.reset(InitialState(settle_s=0.0))
    ts, ps, angs = [], [], []
    seq = 0
    per = round(PERIOD / rig.dt)
    # a frame is written a UART frame time (~2 ms) ahead, so it is in force at the period start
    lead = round(0.002 / rig.dt)
    try:
        for k in range(round(END_S / rig.dt)):
            t_next = (k + lead) * rig.dt
            if (k + lead) % per == 0:
                if abs(t_next - 0.04) < 1e-9:
                    msg: codec.Message = codec.Arm()
                else:
                    msg = codec.SetPressures((round(setpoint_kpa(t_next) * 100), 0, 0, 0, 0, 0))
                os.write(slave, codec.encode_frame(msg, seq))
                seq += 1
            try:
                os.read(slave, 4096)  # the board's frames: not checked here
            except BlockingIOError:
                pass
            rig.step()
            m = plant.read()
            ts.append(rig.k * rig.dt)
            ps.append(m.pressure_pa[0] / 1e3)
            angs.append(np.degrees(m.angle_rad))
    finally:
        rig.close()
        plant.close()
        os.close(master)
        os.close(slave)
    return np.array(ts), np.array(ps), np.array(angs)


@pytest.mark.slow  # the firmware in simavr, run through its emulator (minutes)
@pytest.mark.skipif(
    not IMAGE.exists() or shutil.which("cc") is None, reason="firmware not built (build.sh)"
)
def test_board_actuation_agrees_with_the_firmware_in_simavr() -> None:
    t_b, p_b, a_b = board_twin_series()
    t_f, p_f, a_f = firmware_series()
    line_s = TwinConfig().pneumatics.board_sensor_line_s
    # the firmware side at the twin's sample instants; its angle is the plant's own, the
    # board-actuated twin's is what the board sees (the UART line later)
    p_fw = np.interp(t_b, t_f, p_f)
    a_fw = np.interp(t_b - round(line_s / 5e-4) * 5e-4, t_f, a_f)
    armed = t_b >= 0.1
    dp = np.abs(p_b - p_fw)[armed]
    da = np.abs(a_b - a_fw)[armed]
    print(f"pressure |board twin - firmware| rms {np.sqrt(np.mean(dp**2)):.3f} max {dp.max():.3f}"
          f" kPa; angle rms {np.sqrt(np.mean(da**2)):.3f} max {da.max():.3f} deg")  # fmt: skip
    # measured 0.52 / 1.13 kPa and 0.52 / 1.52 deg: the two regulators act on the same rule but
    # not on the same samples (the firmware's ticks sit 0.3 ms into each plant step, its frames
    # arrive over the UART), so each holds its chamber at its own point within one tick of flow
    # (up to 2.6 kPa venting at 33 kPa); the first inflation differs by up to a tick's flow
    assert np.sqrt(np.mean(dp**2)) <= 0.8 and dp.max() <= 2.0
    assert np.sqrt(np.mean(da**2)) <= 0.8 and da.max() <= 2.5


def test_a_held_chamber_is_trimmed_without_a_limit_cycle() -> None:
    # one board tick per control period: every valve state the board commands is seen
    cfg = TwinConfig().with_overrides(
        {"pneumatics.actuation": "board", "sim.physics_dt_s": 5e-4, "sim.control_period_s": 5e-4}
    )
    plant = TwinPlant(cfg)
    plant.reset(InitialState(settle_s=0.0))
    plant.write(Command.pressures([20e3, 0, 0, 0, 0, 0]))
    p, v = [], []
    for _ in range(1600):
        plant.advance()
        m = plant.read()
        p.append(m.pressure_pa[0])
        v.append(int(m.valve_state[0]))
    plant.close()
    late, v = np.array(p[800:]) / 1e3, v[800:]  # after 0.4 s
    # the trim (0.25 kPa) plus one tick of flow at 20 kPa ((40 - 20) kPa x 0.5 / 5.25 ms)
    # and the 10-bit sensor's count (0.12 kPa)
    assert np.abs(late - 20.0).max() <= 0.25 + 1.9 + 0.12
    switches = sum(a != b for a, b in itertools.pairwise(v))
    print(f"held at {late.min():.2f}..{late.max():.2f} kPa, {switches} switches in 0.4 s")
    assert switches <= 4  # a limit cycle switches every few dead times (> 40 in 0.4 s)


def test_a_host_command_reaches_the_board_regulator_after_its_delay() -> None:
    """``pneumatics.board_command_delay_s`` (the host's frames and tick, ``twin rehearse``'s
    host rows): a pressure step commanded at 0 opens the inflate valve at the first regulator
    tick from the delay on, not before; valve commands and no delay act at once."""
    from twin.physics.board_regulator import BoardActuation

    def first_inflate(delay_s: float) -> float | None:
        pc = TwinConfig().with_overrides({"pneumatics.board_command_delay_s": delay_s}).pneumatics
        board = BoardActuation.of(pc, [3] * 6, [0.0] * 6)
        board.command(True, [20e3, 0, 0, 0, 0, 0], 0.0)
        for k in range(100):
            t = k * 5e-4
            board.tick_pa([0.0] * 6, t)
            if board.valves[0] == 1:
                return t
        return None

    assert first_inflate(0.0) == 0.0
    assert first_inflate(0.0161) == pytest.approx(0.0165, abs=1e-12)  # ticks of 0.5 ms
    pc = TwinConfig().with_overrides({"pneumatics.board_command_delay_s": 0.02}).pneumatics
    board = BoardActuation.of(pc, [3] * 6, [0.0] * 6)
    board.command(True, [20e3, 0, 0, 0, 0, 0], 0.0)
    board.command(False, [2] * 6)  # a valve command: at once, and the pending setpoint dropped
    for k in range(80):
        board.tick_pa([0.0] * 6, k * 5e-4)
    assert board.valves == [2] * 6 and not board.active
