"""Helpers for the rig tests: a first-order fake plant and an emulator in a separate process.

No tests here. The fake plant stands in for the MuJoCo twin where physics is irrelevant.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from twin.plant import CHAMBER_SPACING_RAD, Command, InitialState, Measurement

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
FAKE = "test_rig_support:FirstOrderPlant"
RELAXED_WATCHDOG_MS = 2000


class FirstOrderPlant:
    """Chamber pressures fill/vent exponentially; the tilt vector follows them (first order)."""

    control_period_s = 0.02
    n_chambers = 6
    supply_pa = 60e3
    regulates_pressure = False  # the board's band regulator works on it
    has_pressure_sensors = True
    reports_body_poses = False
    tau_fill_s = 0.3
    tau_vent_s = 0.1
    tau_tilt_s = 0.15
    gain_rad_per_pa = math.radians(0.5) / 1e3  # 0.5 deg per kPa

    def __init__(self, config: str | None = None) -> None:
        self.p = np.zeros(6)
        self.tilt = np.zeros(2)
        self.valves = np.full(6, 3, dtype=np.int8)
        self.t = 0.0

    def reset(self, initial: InitialState) -> Measurement:
        self.p = np.asarray(initial.held_pressure_pa, dtype=float).copy()
        self.tilt = self._target()
        self.t = 0.0
        return self.read()

    def write(self, command: Command) -> None:
        self.valves = np.asarray(command.values, dtype=np.int8)

    def _target(self) -> np.ndarray:
        az = np.arange(6) * CHAMBER_SPACING_RAD + math.pi
        return self.gain_rad_per_pa * np.array([self.p @ np.cos(az), self.p @ np.sin(az)])

    def advance(self) -> None:
        dt = self.control_period_s
        fill = self.valves == 1
        vent = self.valves == 3
        self.p[fill] += (self.supply_pa - self.p[fill]) * (1 - math.exp(-dt / self.tau_fill_s))
        self.p[vent] *= math.exp(-dt / self.tau_vent_s)
        self.tilt += (self._target() - self.tilt) * (1 - math.exp(-dt / self.tau_tilt_s))
        self.t += dt

    def read(self) -> Measurement:
        angle = float(np.hypot(*self.tilt))
        direction = float(math.atan2(self.tilt[1], self.tilt[0]))
        return Measurement(self.t, angle, direction, self.p.copy(), self.valves.copy())

    def close(self) -> None:
        pass


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(TESTS), e.get("PYTHONPATH", "")])
    return e


class Emulator:
    """``python -m twin.cli emulate --plant PLANT ...`` in a child process; ``.path`` is the pty.

    ``plant=None`` puts the MuJoCo twin behind the board. The child's output goes to a file, not
    a pipe nobody reads, so a chatty emulator can never block on a full pipe.
    """

    def __init__(
        self,
        *args: str,
        plant: str | None = FAKE,
        event_log: Path | None = None,
        startup_timeout_s: float = 60.0,
    ) -> None:
        cmd = [sys.executable, "-m", "twin.cli", "emulate", *args]
        if plant is not None:
            cmd += ["--plant", plant]
        if plant == FAKE and "--valve-dead-time-ms" not in args:
            # the board's regulator configured for this plant's valves: no dead time, fill and
            # vent time constants 300 / 100 ms from a 60 kPa supply (FirstOrderPlant)
            cmd += ["--valve-dead-time-ms", "0", "--valve-fill-time-ms", "300",
                    "--valve-vent-time-ms", "100", "--supply-kpa", "60"]  # fmt: skip
        if "--watchdog-ms" not in args:
            # Tests not about the watchdog must not depend on a 100 ms deadline on a loaded CI
            # machine; the watchdog tests pass --watchdog-ms themselves.
            cmd += ["--watchdog-ms", str(RELAXED_WATCHDOG_MS)]
        if event_log is not None:
            cmd += ["--event-log", str(event_log)]
        self.event_log = event_log
        self._out = tempfile.NamedTemporaryFile("w+", prefix="emulator-", suffix=".out")
        self.proc = subprocess.Popen(
            cmd, stdout=self._out, stderr=subprocess.STDOUT, env=env(), text=True
        )
        first = wait_for(self._first_line, startup_timeout_s, step_s=0.02)
        if not first.startswith("/dev/"):
            self.stop()
            raise RuntimeError(f"emulator did not print a device path: {self.output()!r}")
        self.path = first.split()[-1]

    def _first_line(self) -> str:
        lines = self.output().splitlines()
        if lines and (lines[0].startswith("/dev/") or self.proc.poll() is not None):
            return lines[0]
        return "" if self.proc.poll() is None else "(exited)"

    def output(self) -> str:
        """Everything the emulator wrote so far (stdout and stderr)."""
        return Path(self._out.name).read_text()

    def events(self) -> list[dict]:
        import json

        if self.event_log is None or not self.event_log.exists():
            return []
        return [json.loads(x) for x in self.event_log.read_text().splitlines() if x.strip()]

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(5)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(3)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(3)
        self._out.close()

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def wait_for(pred, timeout_s: float, step_s: float = 0.005):
    end = time.perf_counter() + timeout_s
    while time.perf_counter() < end:
        v = pred()
        if v:
            return v
        time.sleep(step_s)
    return pred()


def run_valve_schedule(port: str, run_dir: str | Path, valves, n: int, **plant_options) -> None:
    """``n`` periods of the valve commands ``valves(k)`` on the rig at ``port``, in the one
    episode loop inside a rig session: streamed to ``run_dir/timeseries.csv`` as it goes, and
    ended with all valves exhausted and the log marked whatever happens (the error re-raised)."""
    from twin.experiments.episode import Commands, run_episode
    from twin.rig.host.plant import RigPlant
    from twin.rig.host.session import StreamingCsvLog, rig_session

    plant = RigPlant(port, **plant_options)
    plant.log = StreamingCsvLog(run_dir, dt_s=plant.control_period_s, chamber=0)
    with rig_session(plant):
        run_episode(
            plant, InitialState(), [Commands(n, 0, lambda k: (Command.valves(valves(k)), 0.0))]
        )
