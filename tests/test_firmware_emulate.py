"""``twin emulate --firmware``: the built firmware in simavr as the virtual rig, the host on a real
pty, the twin behind the board's pins.

Checks: the firmware's own valve pins, ADC reading and sensor-line parser agree with the
bridge's pin map and sensor model (a plant that records what it is told); ``twin simulate --rig``
completes against the sketch as flashed with an intact log, and the released robot swings like
the twin without the rig driven by the valve timeline the firmware put on its pins (to the
sensor's resolution); SIGTERM ends the emulator with its summary; flags the image fixes are
refused in one line.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from test_rig_support import env

from twin.plant import Command, InitialState, Measurement
from twin.rig import RigError
from twin.rig.board.emulator import EmulatorConfig, open_pty
from twin.rig.board.firmware_emulator import FirmwareRig
from twin.rig.board.firmware_sim import IMAGE_SENSORS, INCLUDE
from twin.rig.board.regulator import EXHAUST, HOLD, INFLATE
from twin.rig.host.driver import connect

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [
    pytest.mark.slow,  # the firmware in simavr beside the twin, in lockstep, paced to the wall
    pytest.mark.skipif(
        not IMAGE_SENSORS.exists(), reason=f"{IMAGE_SENSORS} not built: run firmware/build.sh"
    ),
    pytest.mark.skipif(
        not (INCLUDE / "sim_avr.h").exists(), reason="libsimavr-dev missing: run firmware/build.sh"
    ),
    pytest.mark.skipif(
        shutil.which("cc") is None and shutil.which("gcc") is None,
        reason="no C compiler for the simavr bridge",
    ),
]


class Recorder:
    """A plant at 1 ms that holds a fixed tilt and pressures and records the valve commands."""

    control_period_s = 0.001
    n_chambers = 6
    regulates_pressure = False
    has_pressure_sensors = True
    reports_body_poses = False

    def __init__(self, angle_deg: float, direction_deg: float, pressures_pa: list[float]):
        self.m = Measurement(0.0, math.radians(angle_deg), math.radians(direction_deg),
                             np.array(pressures_pa), np.full(6, 3, dtype=np.int8))  # fmt: skip
        self.valves: list[int] = [3] * 6

    def reset(self, initial: InitialState) -> Measurement:
        return self.m

    def write(self, command: Command) -> None:
        self.valves = [int(v) for v in command.values]

    def advance(self) -> None:
        pass

    def read(self) -> Measurement:
        return self.m

    def close(self) -> None:
        pass


def test_pins_adc_and_sensor_line_through_the_real_firmware() -> None:
    pressures = [0.0, 12.5e3, 25e3, 37.5e3, 50e3, 57.5e3]  # under the 60 kPa trip
    plant = Recorder(12.34, -56.78, pressures)
    master, slave, path = open_pty()
    rig = FirmwareRig(plant, EmulatorConfig(duration_s=30.0), master, IMAGE_SENSORS,
                      say=lambda s: None)  # fmt: skip
    th = threading.Thread(target=rig.run, daemon=True)
    th.start()
    try:
        drv = connect(path, 115200, 10.0)
        assert drv.info.pressure_fitted == 0x3F and drv.info.protocol_version == 3
        want = [INFLATE, HOLD, EXHAUST, INFLATE, HOLD, EXHAUST]
        deadline = time.monotonic() + 30
        armed, s = False, None
        while time.monotonic() < deadline:
            # (re-)arm: the first sensor lines arrive after the board's boot, and on a loaded
            # machine the 100 ms watchdog may trip between two commands (not what this checks)
            try:
                if not armed:
                    drv.arm(tries=5)
                    armed = True
                drv.set_valves(want)
            except RigError:
                armed = False
                time.sleep(0.05)
                continue
            s = drv.latest()
            if plant.valves == want and s is not None and tuple(s.valves) == tuple(want):
                break
            time.sleep(0.02)
        assert plant.valves == want  # the firmware's drive_valve on pins 22..33, decoded
        assert s is not None and tuple(s.valves) == tuple(want)
        # v3: the firmware says when it applied them, on its own clock (issue 24)
        assert s.valves_since_s <= s.board_time_s and s.valve_changes >= 1
        # the sensor line the bridge formats, parsed by the firmware: 0.01 deg
        assert math.degrees(s.angle_rad) == pytest.approx(12.34, abs=1e-9)
        assert math.degrees(s.direction_rad) == pytest.approx(-56.78, abs=1e-9)
        # 0.5 V + 40 mV/kPa on A0..A5, read by the sketch's interrupt-driven ADC scan (4.88 mV =
        # 0.122 kPa per count) and converted by counts_to_dapa (mid-count, to the nearest 10 Pa)
        assert s.pressure_pa == pytest.approx(pressures, abs=250.0)
        drv.exhaust_all(tries=3)
        drv.close()
    finally:
        rig.stop()
        th.join(30)
        summary = rig.close()
        os.close(master)
        os.close(slave)
    assert summary["host_rx_bytes"] > 0 and summary["sensor_rx_lost"] == 0
    assert summary["pin_changes_unlogged"] == 0


def _twin(*argv: str, cwd: Path) -> dict:
    proc = subprocess.run([sys.executable, "-m", "twin.cli", *argv], capture_output=True,
                          text=True, cwd=cwd, env=env(), timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def _rig_series(folder: Path) -> tuple[np.ndarray, np.ndarray, int]:
    """(time [s] the sample was taken, on the log's clock; angle [deg]; release row) of the
    fresh rows of a rig run."""
    with (folder / "timeseries.csv").open() as fh:
        release = int(fh.readline().rsplit("release sample", 1)[1])
        rows = list(csv.DictReader(fh))
    t_release = float(rows[release]["time_s"])
    rows = [r for r in rows if float(r["fresh"]) > 0]
    t = np.array([float(r["time_s"]) - float(r["sample_age_s"]) for r in rows])
    return t - t_release, np.array([float(r["angle_deg"]) for r in rows]), release


def _twin_on_timeline(changes: list[tuple[int, int]], t_end_us: int) -> np.ndarray:
    """The twin without the rig, chamber 0 driven by ``changes`` ((board us, valve state), the
    firmware's pins as logged), the valves sampled at each 1 ms step boundary as the bridge
    does: (board time [s], angle [deg]) from 0.3 s before the first change."""
    from twin.rig.board.emulator import resolve_plant_factory

    plant = resolve_plant_factory("twin")()  # the emulator's twin: 1 ms steps
    assert plant.control_period_s == pytest.approx(1e-3)
    plant.reset(InitialState(settle_s=0.0))
    k0 = changes[0][0] // 1000 - 300
    out, state, i = [], EXHAUST, 0
    for k in range(k0, t_end_us // 1000):
        while i < len(changes) and changes[i][0] <= k * 1000:
            state = changes[i][1]
            i += 1
        plant.write(Command.valves([state, 3, 3, 3, 3, 3]))
        plant.advance()
        out.append(((k + 1) * 1e-3, math.degrees(plant.read().angle_rad)))
    return np.array(out)


@pytest.fixture
def firmware_rig(tmp_path: Path):
    out, err, events = tmp_path / "emu.out", tmp_path / "emu.err", tmp_path / "events.jsonl"
    # the sketch as flashed (no pressure sensors): the host inflates by valve timing and seals
    # the chamber, so the held state does not depend on the band regulator's limit cycle
    argv = [sys.executable, "-m", "twin.cli", "emulate", "--firmware", "--pressure-sensors",
            "none", "--event-log", str(events)]  # fmt: skip
    with out.open("w") as fo, err.open("w") as fe:
        proc = subprocess.Popen(argv, stdout=fo, stderr=fe, text=True, env=env())
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            if out.read_text().startswith("/dev/"):
                break
            time.sleep(0.05)
        assert out.read_text().startswith("/dev/"), err.read_text()
        yield out.read_text().split()[0], proc, err, events
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)


def test_simulate_on_the_firmware_swings_like_the_twin(firmware_rig, tmp_path: Path) -> None:
    port, proc, err, events = firmware_rig
    # --pace board: simavr falls behind real time on a loaded host, and a host on its own clock
    # then reads the same frame twice (68 fresh rows of 106 seen beside load 10)
    rig = _twin("simulate", "--rig", port, "--pace", "board", "--json", "--no-rrd", "--out", "rig",
                cwd=tmp_path)  # fmt: skip
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(60) == 0  # SIGTERM: the loop ends its step, reports, releases the board
    stderr = err.read_text()
    assert "twin emulate --firmware: board " in stderr and "Traceback" not in stderr
    log = [json.loads(x) for x in events.read_text().splitlines()]
    summary = log[-1]["summary"]
    assert summary["exit"] == "signal" and summary["host_rx_bytes"] > 0
    assert summary["pin_changes_unlogged"] == 0 and summary["host_rx_lost"] == 0

    # the log is intact: completed, no lost or corrupt frame, all rows of the run
    assert rig["plant"] == f"rig {port}"
    status = json.loads((tmp_path / "rig" / "rig_status.json").read_text())
    assert status["status"] == "completed", status
    assert status["summary"]["lost_frames"] == 0 and status["summary"]["bad_frames"] == 0
    assert status["meta"]["pressure_fitted"] == 0
    t_rig, a_rig, release = _rig_series(tmp_path / "rig")
    assert release == 5 and len(a_rig) > 80 and np.all(np.diff(t_rig) > 0)

    # what the firmware did with chamber 0's pins: exhaust, inflate (reset), hold, exhaust
    ch0 = [(e["us"], e["valves"][0]) for e in log if "valves" in e]
    changes = [c for i, c in enumerate(ch0) if i == 0 or c[1] != ch0[i - 1][1]]
    assert [v for _, v in changes][-3:] == [INFLATE, HOLD, EXHAUST], changes
    (t_inf, _), (t_hold, _), (t_exh, _) = changes[-3:]
    assert 0.3 <= (t_hold - t_inf) * 1e-6 <= 0.7  # the host's 0.5 s, in board time

    # The released robot swings like the twin without the rig driven by the same pin timeline:
    # the rig's samples (at the board time the telemetry reports, less their age) against the
    # twin's trajectory from the release on, over one offset: the age counts from the end of
    # the 5.7 ms sensor line, and the release row's frame comes half a period (10 ms) and up
    # to the host's tick jitter before the command reaches the pins: 0..40 ms. Residual: the
    # age in whole ms (+-0.5 ms) and the 0.5 ms offset grid at the swing's peak speed
    # (~300 deg/s: 0.15 + 0.08 deg), the sensor's 0.01 deg.
    ref = _twin_on_timeline(changes[-3:], t_exh + 1_200_000)
    t_ref, a_ref = ref[:, 0] - t_exh * 1e-6, ref[:, 1]
    sel = (t_rig >= -0.1) & (t_rig <= 1.0)
    best = None
    for off in np.arange(-0.03, 0.0605, 0.0005):
        r = a_rig[sel] - np.interp(t_rig[sel] - off, t_ref, a_ref)
        rms = float(np.sqrt(np.mean(r * r)))
        if best is None or rms < best[0]:
            best = (rms, float(np.abs(r).max()), float(off))
    rms, worst, off = best
    held = float(np.interp(0.0, t_ref, a_ref))
    print(f"rig vs twin on the firmware's pin timeline: offset {off * 1e3:.1f} ms, residual rms"
          f" {rms:.3f} deg, max {worst:.3f} deg (held {held:.2f} deg, inflated"
          f" {(t_hold - t_inf) * 1e-3:.1f} ms)")  # fmt: skip
    assert held > 10.0  # a real swing
    assert 0.0 <= off <= 0.04
    assert rms <= 0.15 and worst <= 0.5


@pytest.mark.parametrize("flag", [["--watchdog-ms", "50"], ["--regulator", "twin"],
                                  ["--pressure-sensors", "0x3"], ["--garbage", "0.1"],
                                  [__file__]])  # fmt: skip
def test_flags_the_image_fixes_are_refused_in_one_line(flag: list[str], tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "twin.cli", "emulate", "--firmware", *flag],
                          capture_output=True, text=True, cwd=tmp_path, env=env(),
                          timeout=120)  # fmt: skip
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and flag[0] in lines[0] and "allowed" in lines[0], proc.stderr
