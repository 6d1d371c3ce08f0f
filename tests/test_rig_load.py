"""The host loop keeps the board's 100 ms watchdog fed while the machine is loaded.

Three CPU-bound processes and a disk writer that fsyncs run beside a host and an emulator, each in
its own process (started here, ended by PID in a ``finally``). What is checked is the host's own
worst gap between commands, against the firmware's 100 ms watchdog: a host starved by its own
process (fsync, GC, a thread holding the GIL at normal priority) exceeds it. The emulator gets a
relaxed watchdog so that a hiccup of the emulator's process (or of the VM) cannot end the run
before the host has measured itself; `scripts/rig_load.py` runs the same against `twin emulate`
with its 100 ms watchdog.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from test_rig_support import ROOT, Emulator, env

sys.path.insert(0, str(ROOT / "scripts"))
from machine_load import machine_load

HOST = textwrap.dedent(
    """
    import sys
    from twin.plant import Command
    from twin.rig.plant import RigPlant
    from twin.rig.session import run_rig_session
    plant = RigPlant(sys.argv[1])
    def controller(k, m):
        return Command.valves([1, 3, 3, 3, 3, 3] if k % 50 < 25 else [3, 3, 3, 3, 3, 3])
    run_rig_session(plant, sys.argv[2], controller, int(sys.argv[3]))
    """
)

# A canary at the host's priority that only sleeps 1 ms and records its own worst wake-up gap:
# a stall it shares with the host is the machine's (VM steal, kernel), not the host starving
# itself. Reported with a failure, not part of the criterion.
CANARY = textwrap.dedent(
    """
    import json, os, signal, sys, time
    from twin.rig.realtime import FIFO_PRIORITY
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
    except (AttributeError, OSError):
        pass
    worst, at, last, t0 = 0.0, 0.0, time.perf_counter(), time.perf_counter()
    def done(*_):
        with open(sys.argv[1], "w") as fh:
            json.dump({"worst_gap_s": worst, "at_s": at}, fh)
        sys.exit(0)
    signal.signal(signal.SIGTERM, done)
    while True:
        time.sleep(0.001)
        now = time.perf_counter()
        if now - last > worst:
            worst, at = now - last, now - t0
        last = now
    """
)


@pytest.mark.slow
def test_host_loop_survives_cpu_and_fsync_load(tmp_path: Path) -> None:
    runs, periods = 2, 150
    results = []
    canary_out = tmp_path / "canary.json"
    canary = subprocess.Popen([sys.executable, "-c", CANARY, str(canary_out)], env=env(), cwd=ROOT)
    with machine_load(cpu=3, disk_dir=tmp_path / "disk", max_s=120):
        for i in range(runs):
            with Emulator() as emu:
                run = tmp_path / f"run{i}"
                proc = subprocess.run(
                    [sys.executable, "-c", HOST, emu.path, str(run), str(periods)],
                    capture_output=True, text=True, env=env(), cwd=ROOT, timeout=60,
                )  # fmt: skip
            granted = "SCHED_FIFO" in proc.stderr or "nice -" in proc.stderr
            results.append((proc, json.loads((run / "status.json").read_text()), granted))
    canary.terminate()
    canary.wait(10)
    machine = json.loads(canary_out.read_text()) if canary_out.exists() else {}
    for proc, status, granted in results:
        if not granted:
            pytest.skip(f"no real-time priority granted on this machine: {proc.stderr.strip()}")
        s = status["summary"]
        assert status["status"] == "completed", (status["reason"], s)
        assert status["rows"] == periods  # one row per step, logged before the step
        # the board's watchdog deadline, measured by the host itself
        assert 0 < s["max_command_gap_s"] < 0.1, (s, {"canary": machine})
        assert s["end_sequence"]["exhaust_all"] == s["end_sequence"]["disarm"] == "confirmed"
