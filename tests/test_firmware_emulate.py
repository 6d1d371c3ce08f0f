"""``twin emulate --firmware``: the built firmware (firmware/build/softtwin_rig_sensors.elf) in
simavr as the virtual rig, the host on a real pty, the twin behind the board's pins.

Checks: the firmware's own valve pins, ADC reading and sensor-line parser agree with the
bridge's pin map and sensor model (a plant that records what it is told); ``twin simulate --rig``
completes against it with an intact log, and the released robot swings like ``twin simulate``
without the rig (same trajectory after a measurement delay, scaled by the held angle); SIGTERM
ends the emulator with its summary; flags the image fixes are refused in one line.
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
from twin.rig.driver import connect
from twin.rig.emulator import EmulatorConfig, open_pty
from twin.rig.firmware_emulator import EXHAUST, HOLD, INFLATE, FirmwareRig
from twin.rig.firmware_sim import IMAGE_SENSORS, INCLUDE

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [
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
    pressures = [0.0, 12.5e3, 25e3, 37.5e3, 50e3, 60e3]
    plant = Recorder(12.34, -56.78, pressures)
    master, slave, path = open_pty()
    rig = FirmwareRig(plant, EmulatorConfig(duration_s=30.0), master, IMAGE_SENSORS,
                      say=lambda s: None)  # fmt: skip
    th = threading.Thread(target=rig.run, daemon=True)
    th.start()
    try:
        drv = connect(path, 115200, 10.0)
        assert drv.info.pressure_fitted == 0x3F and drv.info.protocol_version == 2
        deadline = time.monotonic() + 20
        while True:  # the first sensor lines arrive after the board's boot
            try:
                drv.arm(tries=5)
                break
            except RigError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        want = [INFLATE, HOLD, EXHAUST, INFLATE, HOLD, EXHAUST]
        deadline = time.monotonic() + 20
        while plant.valves != want and time.monotonic() < deadline:
            drv.set_valves(want)  # also feeds the 100 ms watchdog
            time.sleep(0.02)
        assert plant.valves == want  # the firmware's drive_valve on pins 22..33, decoded
        s = drv.latest()
        assert s is not None and tuple(s.valves) == tuple(want)
        # the sensor line the bridge formats, parsed by the firmware: 0.01 deg
        assert math.degrees(s.angle_rad) == pytest.approx(12.34, abs=1e-9)
        assert math.degrees(s.direction_rad) == pytest.approx(-56.78, abs=1e-9)
        # 0.5 V + 40 mV/kPa on A0..A5, read by analogRead (4.88 mV = 0.122 kPa per count) and
        # converted by the sketch's read_pressure_dapa (integer division: one more count)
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


def _series(folder: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(time [s] minus sample age, signed angle [deg], fresh, release row) of a run."""
    with (folder / "timeseries.csv").open() as fh:
        release = int(fh.readline().rsplit("release sample", 1)[1])
        rows = list(csv.DictReader(fh))
    col = lambda k: np.array([float(r[k]) for r in rows])  # noqa: E731
    return col("time_s") - col("sample_age_s"), col("signed_angle_deg"), col("fresh"), release


def _fit(t_rig: np.ndarray, a_rig: np.ndarray, t_twin: np.ndarray, a_twin: np.ndarray):
    """The rig's samples against the twin's trajectory delayed by ``lag`` and scaled by ``s``:
    the (residual rms, max, lag, s) with the smallest rms over lags 0..100 ms."""
    best = None
    for lag in np.arange(0.0, 0.1005, 0.001):
        ref = np.interp(t_rig - lag, t_twin, a_twin)
        s = float(ref @ a_rig / (ref @ ref))
        r = a_rig - s * ref
        rms = float(np.sqrt(np.mean(r * r)))
        if best is None or rms < best[0]:
            best = (rms, float(np.abs(r).max()), float(lag), s)
    return best


@pytest.fixture
def firmware_rig(tmp_path: Path):
    out, err, events = tmp_path / "emu.out", tmp_path / "emu.err", tmp_path / "events.jsonl"
    argv = [sys.executable, "-m", "twin.cli", "emulate", "--firmware", "--event-log", str(events)]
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
    rig = _twin("simulate", "--rig", port, "--json", "--no-rrd", "--out", "rig", cwd=tmp_path)
    twin = _twin("simulate", "--json", "--no-rrd", "--out", "twin", cwd=tmp_path)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(60) == 0  # SIGTERM: the loop ends its step, reports, releases the board
    stderr = err.read_text()
    assert "twin emulate --firmware: board " in stderr and "Traceback" not in stderr
    summary = json.loads(events.read_text().splitlines()[-1])["summary"]
    assert summary["exit"] == "signal" and summary["host_rx_bytes"] > 0
    assert summary["pin_changes_unlogged"] == 0 and summary["host_rx_lost"] == 0

    # the log is intact: completed, no lost or corrupt frame, as many rows as the twin's run
    assert rig["plant"] == f"rig {port}"
    status = json.loads((tmp_path / "rig" / "rig_status.json").read_text())
    assert status["status"] == "completed", status
    assert status["summary"]["lost_frames"] == 0 and status["summary"]["bad_frames"] == 0
    assert status["meta"]["pressure_fitted"] == 0x3F
    t_r, a_r, fresh, rel_r = _series(tmp_path / "rig")
    t_t, a_t, _, rel_t = _series(tmp_path / "twin")
    assert rel_r == rel_t and len(a_r) == len(a_t)
    assert np.all(np.diff(t_r[fresh > 0]) > 0)  # board time, monotonic
    # the firmware exhausted chamber 0 at the release, as the host commanded
    valves = [e["valves"][0] for e in map(json.loads, events.read_text().splitlines())
              if "valves" in e]  # fmt: skip
    assert INFLATE in valves and valves[-1] == EXHAUST

    # the released robot swings like the twin: over the 1 s after release, the rig's fresh
    # samples (at the board time each was taken) follow the twin's trajectory delayed by the
    # rig's measurement chain and scaled by the held angle. Lag: the host's tick half a period
    # after the telemetry frame (10 ms), the sensor line's 5.7 ms at 38400 baud, the 1 ms
    # lockstep: well under 100 ms. Scale: the firmware's band regulator (+-0.5 kPa, its loop
    # ~0.8 ms with six analogRead) limit-cycles on the twin's 5 ms valve dead time (seen: 32..40
    # kPa for 33), so the held angle is within +-20 % of the twin's. Residual: the body is not
    # at rest at release (that limit cycle), the twin's 20 ms samples are interpolated (~0.3
    # deg at the swing's curvature), the sensor's 0.01 deg.
    t0 = t_t[rel_t]
    sel = (fresh > 0) & (t_r >= t0) & (t_r <= t0 + 1.0)
    rms, worst, lag, s = _fit(t_r[sel], a_r[sel], t_t, a_t)
    print(f"rig vs twin after release: lag {lag * 1e3:.0f} ms, scale {s:.3f}, residual rms"
          f" {rms:.2f} deg, max {worst:.2f} deg; metrics rig {rig['metrics']['swing_deg']:.2f}"
          f" twin {twin['metrics']['swing_deg']:.2f} deg swing")  # fmt: skip
    assert 0.0 <= lag <= 0.06 and 0.8 <= s <= 1.2
    assert rms <= 1.0 and worst <= 3.0
    assert rig["metrics"]["overshoot_deg"] == pytest.approx(
        s * twin["metrics"]["overshoot_deg"], abs=1.5
    )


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
