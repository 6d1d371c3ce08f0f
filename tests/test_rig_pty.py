"""Host <-> virtual rig over real pseudo-terminals, the emulator in a separate process."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import serial
from test_rig_support import ROOT, Emulator, env, run_valve_schedule, wait_for

from twin.experiments.runlog import PRESSURE_COLUMNS, SCALAR_COLUMNS, VALVE_COLUMNS, RunRecord
from twin.plant import Command, InitialState, Measurement, PlantError
from twin.rig import RigError
from twin.rig.host.driver import RigDriver, connect
from twin.rig.host.plant import RigPlant
from twin.rig.host.session import StreamingCsvLog
from twin.rig.host.transport import describe_open_error
from twin.rig.protocol import codec

pytestmark = pytest.mark.slow  # a virtual rig in another process per test, runs over a real pty


def _until_refused(drv: RigDriver, timeout_s: float = 5.0) -> None:
    """Poll ``check_link`` until the board's refusal arrives (raises), however loaded the machine
    is; returns only if none came within ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        drv.check_link()
        time.sleep(0.01)


def test_handshake_and_ping() -> None:
    args = ("--pressure-sensors", "0x03", "--angle-limit-deg", "30", "--watchdog-ms", "100")
    with Emulator(*args) as emu:
        drv = connect(emu.path)
        try:
            info = drv.info
            assert info.protocol_version == 3 and info.n_chambers == 6
            assert info.runs_on_board(codec.KIND_SMC) and info.runs_on_board(codec.KIND_PID)
            assert info.ctrl_image_max == 140
            assert info.pressure_fitted == 0x03 and info.chambers_fitted == 0x3F
            assert info.angle_limit_rad == pytest.approx(0.5236, abs=1e-4)
            assert info.watchdog_s == 0.1 and info.telemetry_period_s == 0.02
            assert drv.ping() < 2.0  # a reply at all (a loaded machine may take long)
            s = drv.wait_telemetry(drv.telemetry_count, 2.0)
            assert s is not None and s.state == codec.RigState.DISARMED
            # v3: when the valve states last changed (at boot: none since), on the board clock
            assert s.valves_since_s <= s.board_time_s and s.valve_changes == 0
        finally:
            drv.close()


def test_handshake_retries_through_board_boot(tmp_path: Path) -> None:
    """A Mega resets when the port opens; its bootloader ignores the host for ~1-2 s: the
    HELLOs sent meanwhile are lost, the host keeps sending, and the board answers the first one
    it hears after booting (boot junk on the line does not matter)."""
    events = tmp_path / "events.jsonl"
    with Emulator("--boot-delay-s", "1.5", "--protocol-version", "1", event_log=events) as emu:
        drv = connect(emu.path, handshake_timeout_s=4.0)
        try:
            hellos = [e for e in emu.events() if e.get("rx") == "HELLO"]
            assert len(hellos) == 1 and hellos[0]["seq"] >= 1  # the bootloader ate the others
            # a v1 board (19-byte CAPS) is accepted, without the controller on board
            assert drv.info.protocol_version == 1 and drv.info.capabilities == 0
            assert not drv.info.runs_on_board(codec.KIND_SMC)
        finally:
            drv.close()
    with Emulator("--boot-delay-s", "3") as emu, pytest.raises(RigError) as ei:
        connect(emu.path, handshake_timeout_s=0.5)
    assert str(ei.value).startswith(f"rig at {emu.path}: no answer to HELLO within 0.5 s")


def test_wrong_protocol_version_is_one_line_error() -> None:
    with Emulator("--protocol-version", "7") as emu, pytest.raises(RigError) as ei:
        connect(emu.path)
    msg = str(ei.value)
    assert "\n" not in msg and emu.path in msg and "protocol version 7" in msg


def test_missing_port_is_one_line_error() -> None:
    with pytest.raises(RigError) as ei:
        RigPlant("/dev/ttyNOPE42")
    assert str(ei.value) == (
        "serial port /dev/ttyNOPE42 does not exist (is the board plugged in? try ls /dev/ttyACM*)"
    )


def test_not_permitted_and_busy_are_one_line_errors(tmp_path: Path) -> None:
    exc = serial.SerialException(
        errno.EACCES, "could not open port /dev/ttyACM0: Permission denied"
    )
    assert describe_open_error("/dev/ttyACM0", exc).startswith(
        "serial port /dev/ttyACM0: permission"
    )
    with Emulator() as emu:
        if os.geteuid() != 0:
            os.chmod(emu.path, 0)
            with pytest.raises(RigError, match=f"{emu.path}: permission denied"):
                RigDriver(emu.path)
            os.chmod(emu.path, 0o620)
        first = RigDriver(emu.path)
        try:
            with pytest.raises(RigError) as ei:
                RigDriver(emu.path)
            assert str(ei.value) == f"serial port {emu.path} is busy (another program has it open)"
        finally:
            first.close()


def test_watchdog_exhausts_and_latches(tmp_path: Path) -> None:
    """The trip is judged on the board's clock (the emulator's event log), not on when this
    process happened to wake up: robust on a loaded machine, still exact about the deadline."""
    log = tmp_path / "events.jsonl"
    with Emulator("--watchdog-ms", "100", event_log=log) as emu:
        drv = connect(emu.path)
        try:
            wait_for(lambda: (s := drv.latest()) and s.sample_count > 0, 5.0)
            drv.arm(tries=3)
            for _ in range(3):
                drv.set_valves([1, 2, 2, 2, 2, 2])
                time.sleep(0.02)
            s = wait_for(lambda: (x := drv.latest()) and x.state == codec.RigState.FAULT and x, 2.0)
            assert s and s.faults & codec.Fault.WATCHDOG and s.valves == (3,) * 6
            ev = wait_for(lambda: [e for e in emu.events() if e.get("faults")], 2.0)
            trip = ev[0]
            last = max((e for e in emu.events() if e.get("rx") and e["us"] <= trip["us"]),
                       key=lambda e: e["us"])  # fmt: skip
            dt_ms = (trip["us"] - last["us"]) * 1e-3
            slack_ms = 2.0 + trip["loop_gap_max_us"] * 1e-3  # poll period + the worst stall
            assert 100.0 < dt_ms <= 100.0 + slack_ms, (dt_ms, slack_ms)
            drv.set_valves([1, 1, 1, 1, 1, 1])
            with pytest.raises(RigError, match="fault latched"):
                _until_refused(drv)
            assert drv.latest().valves == (3,) * 6
            drv.arm()  # re-arming clears the latch
            drv.set_valves([1, 3, 3, 3, 3, 3])
            assert wait_for(lambda: drv.latest().valves[0] == 1, 5.0)
        finally:
            drv.close()


def test_pressure_setpoint_without_sensor_is_refused() -> None:
    with Emulator("--pressure-sensors", "none") as emu:
        drv = connect(emu.path)
        try:
            wait_for(lambda: (s := drv.latest()) and s.sample_count > 0, 5.0)
            drv.arm()
            drv.set_pressures([10e3, 0, 0, 0, 0, 0])
            with pytest.raises(RigError, match="NO_PRESSURE_SENSOR"):
                _until_refused(drv)
        finally:
            drv.close()


def _inflate_until_error(plant: RigPlant, chamber: int = 0, periods: int = 200) -> PlantError:
    plant.reset(InitialState(settle_s=0.1))
    states = [3] * 6
    states[chamber] = 1
    with pytest.raises(PlantError) as ei:
        for _ in range(periods):
            plant.write(Command.valves(states))
            plant.advance()
    return ei.value


def test_angle_limit_trips_and_host_says_why() -> None:
    with Emulator("--angle-limit-deg", "5") as emu:
        plant = RigPlant(emu.path)
        try:
            err = _inflate_until_error(plant)
            assert "angle limit exceeded" in str(err) and emu.path in str(err)
            assert plant.driver.latest().valves == (3,) * 6
            with pytest.raises(RigError, match="LIMIT_ACTIVE"):
                plant.driver.arm()  # still bent: arming refused
        finally:
            plant.close()


def test_pressure_limit_trips_and_host_says_why() -> None:
    args = ("--pressure-sensors", "all", "--max-pressure-kpa", "20", "--angle-limit-deg", "90")
    with Emulator(*args) as emu:
        plant = RigPlant(emu.path)
        try:
            err = _inflate_until_error(plant, chamber=2)
            assert "pressure limit exceeded" in str(err)
            s = plant.driver.latest()
            assert s.valves == (3,) * 6 and s.faults & codec.Fault.PRESSURE_LIMIT
        finally:
            plant.close()


def test_reset_regulates_pressure_with_sensors() -> None:
    with Emulator("--pressure-sensors", "all") as emu:
        plant = RigPlant(emu.path)
        try:
            # the emulator drops the physics of its stalls beyond 0.2 s (counted overruns): on
            # a loaded host 0.6 s of wall time filled the chamber to 26 kPa only
            m = plant.reset(InitialState.chamber_held(1, 30e3, settle_s=1.5))
            assert m.t_s == 0.0 and m.fresh
            assert m.pressure_pa[1] == pytest.approx(30e3, abs=1.5e3)
            assert m.angle_rad > 0.1
        finally:
            plant.close()


def test_sensor_link_loss_trips_and_refuses_arming() -> None:
    # the sensor stops 4 s after the emulator boots: after the host's handshake and arming even
    # on a loaded machine (1 s was not: arming itself was refused), and the run outlasts it
    with Emulator("--sensor-stop-after-s", "4.0") as emu:
        plant = RigPlant(emu.path, max_missing=100)
        try:
            err = _inflate_until_error(plant, periods=400)
            assert "orientation sensor link lost" in str(err)
            with pytest.raises(RigError, match="SENSOR_LINK_DOWN"):
                plant.driver.arm()
        finally:
            plant.close()


def test_dropped_sensor_samples_are_held_and_counted() -> None:
    with Emulator(
        "--sensor-drop", "0.3", "--sensor-latency-ms", "5", "--sensor-jitter-ms", "5"
    ) as emu:
        plant = RigPlant(emu.path, max_missing=20)
        try:
            plant.reset(InitialState(settle_s=0.1))
            fresh = []
            for _ in range(100):
                plant.write(Command.valves([2] * 6))
                plant.advance()
                fresh.append(plant.read().fresh)
            s = plant.summary()
            assert s["stale_samples"] == fresh.count(False) > 10
            assert s["lost_frames"] == 0
        finally:
            plant.close()


def test_link_fault_injection_counted_not_fatal() -> None:
    args = ("--garbage", "0.05", "--drop-frames", "0.02", "--split-frames", "0.2", "--seed", "3")
    with Emulator(*args) as emu:
        # frames are lost and garbled both ways: ARM and the end are resent until confirmed
        plant = RigPlant(emu.path, max_lost_frames=1000, max_bad_frames=1000, max_missing=20,
                         arm_tries=10, end_tries=10)  # fmt: skip
        try:
            plant.reset(InitialState(settle_s=0.1))
            for _ in range(250):
                plant.write(Command.valves([2] * 6))
                plant.advance()
                m = plant.read()
                assert 0 <= m.angle_rad < 0.5 and set(m.valve_state) <= {1, 2, 3}
            s = plant.summary()
            assert s["lost_frames"] > 0 and s["bad_frames"] > 0
        finally:
            plant.close()


def _csv_rows(path: Path) -> list[str]:
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# softtwin run; control period 0.02 s; chamber 0;")
    header = [c[0] for c in SCALAR_COLUMNS] + PRESSURE_COLUMNS + VALVE_COLUMNS
    assert lines[1].split(",") == header
    return lines[2:]


def test_disconnect_mid_run_names_port_and_keeps_log(tmp_path: Path) -> None:
    emu = Emulator()
    try:
        killed = []

        def valves(k: int) -> list[int]:
            if k == 60:
                emu.kill()
                killed.append(k)
            return [2] * 6

        with pytest.raises(PlantError) as ei:
            run_valve_schedule(emu.path, tmp_path / "run", valves, 500)
        assert killed and emu.path in str(ei.value) and "\n" not in str(ei.value)
        status = json.loads((tmp_path / "run" / "status.json").read_text())
        rows = _csv_rows(tmp_path / "run" / "timeseries.csv")
        assert status["status"] == "aborted" and emu.path in status["reason"]
        assert status["rows"] == len(rows) >= 60
        assert all(len(r.split(",")) == len(SCALAR_COLUMNS) + 12 for r in rows)
    finally:
        emu.stop()


HOST_SCRIPT = textwrap.dedent(
    """
    import signal, sys
    # SIGINT may be inherited as ignored (a job started in the background, some CI runners):
    # then Python installs no KeyboardInterrupt handler and the signal would do nothing
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from test_rig_support import run_valve_schedule
    def valves(k):
        if k == 5:
            print("running", flush=True)
        return [1, 3, 3, 3, 3, 3] if k < 25 else [2, 3, 3, 3, 3, 3]
    run_valve_schedule(sys.argv[1], sys.argv[2], valves, 100000)
    """
)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_to_host_flushes_log_marks_aborted_and_exhausts(tmp_path: Path, sig) -> None:
    events = tmp_path / "events.jsonl"
    with Emulator(event_log=events) as emu:
        run = tmp_path / "run"
        host = subprocess.Popen(
            [sys.executable, "-c", HOST_SCRIPT, emu.path, str(run)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env(), cwd=ROOT, text=True,
        )  # fmt: skip
        try:
            assert host.stdout.readline().strip() == "running"
            time.sleep(0.6)
            host.send_signal(sig)
            host.wait(5)
        finally:
            if host.poll() is None:
                host.kill()
        status = json.loads((run / "status.json").read_text())
        rows = _csv_rows(run / "timeseries.csv")
        assert status["status"] == "aborted"
        assert ("SIGINT" if sig == signal.SIGINT else "SIGTERM") in status["reason"]
        assert status["rows"] == len(rows) >= 30
        # a telemetry frame in flight when the signal lands may be counted lost; a clean link
        # losing nothing is checked in the tests above and in test_rig_bench_twin
        assert status["summary"]["lost_frames"] <= 1
        rx = [e["rx"] for e in emu.events() if "rx" in e]
        last_valves = max(i for i, name in enumerate(rx) if name == "SET_VALVES")
        tail = rx[last_valves:]
        assert "EXHAUST_ALL" in tail and "DISARM" in tail[tail.index("EXHAUST_ALL") :], (
            f"no EXHAUST_ALL then DISARM after the last command: {rx[-5:]}"
        )
        assert status["summary"]["end_sequence"]["disarm"] == "confirmed"


def test_streaming_log_matches_runlog_write_csv(tmp_path: Path) -> None:
    m = Measurement(0.02, 0.1, 3.0, np.arange(6) * 1e3, np.full(6, 3), False, 0.013)
    log = StreamingCsvLog(tmp_path, dt_s=0.02, chamber=0, extra_columns=["smc_s"])
    log.append(m, reference_rad=0.05, command_pa=1000.0, signals={"smc_s": 0.5})
    log.abort("test: cable pulled")
    rec = RunRecord(
        dt=0.02, chamber=0, t_s=np.array([0.02]), angle_rad=np.array([0.1]),
        direction_rad=np.array([3.0]), signed_angle_rad=np.array([m.signed_angle_rad(0)]),
        reference_rad=np.array([0.05]), command_pa=np.array([1000.0]),
        pressure_pa=(np.arange(6) * 1e3)[None], valve_state=np.full((1, 6), 3),
        fresh=np.array([False]), sample_age_s=np.array([0.013]),
        controller_signals={"smc_s": np.array([0.5])},
    )  # fmt: skip
    rec.write_csv(tmp_path / "ref.csv")
    assert (tmp_path / "timeseries.csv").read_text() == (tmp_path / "ref.csv").read_text()
    st = json.loads((tmp_path / "status.json").read_text())
    assert st["status"] == "aborted" and st["reason"] == "test: cable pulled" and st["rows"] == 1


def test_open_rig_plant_streams_log_and_close_marks_status(tmp_path: Path) -> None:
    """The lead's loop style: plain try/finally plant.close(), no session wrapper."""
    from twin.cli.rig import open_rig_plant

    with Emulator() as emu:
        for name, fail in (("ok", False), ("interrupted", True)):
            plant = open_rig_plant(emu.path, log_dir=tmp_path / name, chamber=1)
            with pytest.raises(KeyboardInterrupt) if fail else contextlib.nullcontext():
                try:
                    plant.reset(InitialState(settle_s=0.1))
                    for k in range(20):
                        if fail and k == 10:
                            raise KeyboardInterrupt
                        plant.write(Command.valves([2] * 6))
                        plant.advance()
                finally:
                    plant.close()
            st = json.loads((tmp_path / name / "rig_status.json").read_text())
            lines = (tmp_path / name / "rig_stream.csv").read_text().splitlines()
            assert st["rows"] == len(lines) - 2 == (11 if fail else 21)
            assert st["status"] == ("aborted" if fail else "completed")
            if fail:
                assert st["reason"] == "interrupted (SIGINT / Ctrl-C)"
