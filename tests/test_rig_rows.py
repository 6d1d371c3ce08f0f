"""What a rig run logs and commands: held rows, open loop without pressure sensors, and the
board's own pressure regulator behind the virtual rig (each against a real pseudo-terminal)."""

from __future__ import annotations

import itertools
import math
import time
from pathlib import Path

import pytest
from test_rig_support import Emulator, wait_for

from twin.plant import Command, InitialState, PlantError
from twin.rig.host.driver import connect
from twin.rig.host.plant import RigPlant
from twin.rig.protocol import codec

pytestmark = pytest.mark.slow  # a virtual rig in another process per test


def test_held_rows_say_so_and_their_age_grows(tmp_path: Path) -> None:
    """30 % of the telemetry frames are dropped: a period without a new frame repeats the last
    frame's values with fresh = False, and its time and sample age advance together (never a
    repeated timestamp)."""
    with Emulator("--drop-frames", "0.3", "--seed", "5") as emu:
        # 30 % of the board's frames are lost, ACKs included: ARM is resent until one gets
        # through (3 tries would fail 2.7 % of runs by design)
        plant = RigPlant(emu.path, max_missing=30, max_lost_frames=60, arm_tries=12, end_tries=12)
        try:
            rows = [plant.reset(InitialState(settle_s=0.1))]
            for _ in range(120):
                plant.write(Command.valves([2] * 6))
                plant.advance()
                rows.append(plant.read())
        finally:
            plant.close()
    held = [i for i, m in enumerate(rows) if m.extras["held_s"] > 0]
    assert len(held) > 10
    # no timestamp repeats: a held row is later than the row before, a new frame later than the
    # frame before (a held row's time is an estimate: board time + host time since that frame)
    assert all(b.t_s > a.t_s for a, b in itertools.pairwise(rows) if b.extras["held_s"] > 0)
    t_new = [m.t_s for m in rows if m.extras["held_s"] == 0]
    assert all(b > a for a, b in itertools.pairwise(t_new))
    for i in held:
        m, prev = rows[i], rows[i - 1]
        assert not m.fresh
        assert m.extras["seq"] == prev.extras["seq"]  # the same frame as the row before
        # time and age advance by the same host time since the row before
        assert m.sample_age_s - prev.sample_age_s == pytest.approx(m.t_s - prev.t_s, abs=1e-9)
        board_t = m.extras["board_time_s"] - rows[0].extras["board_time_s"]  # row 0: t = 0
        assert m.t_s - board_t == pytest.approx(m.extras["held_s"], abs=1e-9)


def test_open_loop_without_pressure_sensors_sends_valves(tmp_path: Path) -> None:
    events = tmp_path / "events.jsonl"
    with Emulator("--pressure-sensors", "none", event_log=events) as emu:
        plant = RigPlant(emu.path)
        try:
            plant.reset(InitialState.chamber_held(0, 20e3, settle_s=0.1))
            for _ in range(15):  # open loop after the release: zero setpoints
                plant.write(Command.pressures([0.0] * 6))
                plant.advance()
            assert plant.read().valve_state.tolist() == [3] * 6
            with pytest.raises(PlantError) as ei:
                plant.write(Command.pressures([0.0, 5e3, 0.0, 0.0, 0.0, 0.0]))
            msg = str(ei.value)
            assert "\n" not in msg and "chamber 1" in msg and "no pressure sensors" in msg
        finally:
            plant.close()
        rx = [e["rx"] for e in wait_for(emu.events, 5.0) if "rx" in e]
    assert "SET_PRESSURES" not in rx and rx.count("SET_VALVES") > 15


def test_virtual_rig_regulates_with_the_boards_regulator() -> None:
    """Default --regulator firmware, MuJoCo twin behind: the board's predictive regulator never
    inflates at or above the setpoint nor exhausts at or below it (in every telemetry frame, the
    valve against the pressure of the same frame), it fills the chamber and holds, and the pressure
    stays within the hold band (+ 0.5 kPa: the breathing of the held chamber) once settled."""
    with Emulator("--pressure-sensors", "all", plant="twin") as emu:
        drv = connect(emu.path)
        try:
            wait_for(lambda: (s := drv.latest()) and s.sample_count > 0, 5.0)
            drv.arm(tries=3)
            band = round(drv.info.pressure_band_pa / 10)
            frames = []
            n = drv.telemetry_count
            end = time.perf_counter() + 1.5
            while time.perf_counter() < end:
                drv.set_pressures([20e3, 0, 0, 0, 0, 0])
                s = drv.wait_telemetry(n, 0.1)
                if s is not None:
                    n = drv.telemetry_count
                    frames.append(s)
                time.sleep(0.01)
        finally:
            drv.close()
    armed = [s for s in frames if s.state == codec.RigState.ARMED]
    assert len(armed) > 30
    for s in armed:
        p = round(s.pressure_pa[0] / 10)
        assert not (s.valves[0] == 1 and p >= 2000), (p, s.valves)
        assert not (s.valves[0] == 3 and p <= 2000), (p, s.valves)
        assert s.valves[1:] == (3,) * 5  # setpoint 0 exhausts
    # the vented chamber was filled (a 20 kPa fill takes ~4 ms, between two 20 ms frames) and
    # is held
    assert max(s.pressure_pa[0] for s in armed) > 20e3 - 10 * band
    assert 2 in {s.valves[0] for s in armed}
    late = [s.pressure_pa[0] for s in armed[len(armed) // 3 :]]
    assert max(abs(p - 20e3) for p in late) <= 10 * band + 500.0
    assert not math.isnan(armed[-1].pressure_pa[0])


def test_frame_error_rate_over_its_window_ends_the_run() -> None:
    """~40 corrupt frames per second (garbage before 80 % of the frames): more than 25 within
    2 s ends the run with a one-line reason naming the window (the >50-in-15-s run that still
    completes is in test_rig_faults)."""
    with Emulator("--garbage", "0.8", "--seed", "2") as emu:
        plant = RigPlant(emu.path, max_missing=50)
        try:
            with pytest.raises(PlantError) as ei:
                plant.reset(InitialState(settle_s=0.1))
                for _ in range(250):
                    plant.write(Command.valves([2] * 6))
                    plant.advance()
        finally:
            plant.close()
    msg = str(ei.value)
    assert "\n" not in msg and emu.path in msg
    assert "corrupt frames received within 2 s; allowed: 25 (max_bad_frames)" in msg
    assert plant.end_sequence["exhaust_all"] == plant.end_sequence["disarm"] == "confirmed"
