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


@pytest.mark.slow
def test_host_loop_survives_cpu_and_fsync_load(tmp_path: Path) -> None:
    runs, periods = 2, 150
    results = []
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
    for proc, status, granted in results:
        if not granted:
            pytest.skip(f"no real-time priority granted on this machine: {proc.stderr.strip()}")
        s = status["summary"]
        assert status["status"] == "completed", (status["reason"], s)
        assert status["rows"] == periods  # one row per step, logged before the step
        # the board's watchdog deadline, measured by the host itself
        assert 0 < s["max_command_gap_s"] < 0.1, s
        assert s["end_sequence"]["exhaust_all"] == s["end_sequence"]["disarm"] == "confirmed"
