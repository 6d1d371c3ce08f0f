"""The host loop keeps the board's 100 ms watchdog fed while the machine is loaded.

Three CPU-bound processes and a disk writer that fsyncs run beside a host and an emulator, each in
its own process (started here, ended by PID in a ``finally``). What is checked is the host's own
worst gap between commands, against the firmware's 100 ms watchdog: a host starved by its own
process (fsync, GC, a thread holding the GIL at normal priority) exceeds it. The emulator gets a
relaxed watchdog so that a hiccup of the emulator's process (or of the VM) cannot end the run
before the host has measured itself; `scripts/rig_load.py` runs the same against `twin emulate`
with its 100 ms watchdog.

A run whose worst gap a same-priority canary shared (the canary missed all but 30 ms of it: the
machine did not run either) is measured again, at most twice per test, and reported; the host's
gap is never relaxed.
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
    from test_rig_support import run_valve_schedule
    def valves(k):
        return [1, 3, 3, 3, 3, 3] if k % 50 < 25 else [3, 3, 3, 3, 3, 3]
    run_valve_schedule(sys.argv[1], sys.argv[2], valves, int(sys.argv[3]))
    """
)

# A canary at the host's priority that only sleeps 1 ms and appends each wake-up gap over 20 ms
# (its end on CLOCK_MONOTONIC, the host's clock too, and its length) to a file as it happens.
# A stall the canary shares with the host is the machine's, not the host starving itself: on
# this 2-core VM a vCPU is now and then not run for ~100 ms (perf sched: no event at all on that
# CPU, timer interrupts included), about once per 8 minutes under load.
CANARY = textwrap.dedent(
    """
    import os, sys, time
    from twin.rig.realtime import FIFO_PRIORITY
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
    except (AttributeError, OSError):
        pass
    out, last = open(sys.argv[1], "a", buffering=1), time.monotonic()
    while True:
        time.sleep(0.001)
        now = time.monotonic()
        if now - last > 0.02:
            out.write(f"{now:.6f} {now - last:.6f}\\n")
        last = now
    """
)


def machine_stalled(canary_log: Path, gap_end_s: float, gap_s: float) -> bool:
    """The canary itself missed most of the host's worst gap: a machine stall, not the host."""
    if not canary_log.exists():
        return False
    for row in canary_log.read_text().splitlines():
        end, length = (float(x) for x in row.split())
        overlap = min(end, gap_end_s) - max(end - length, gap_end_s - gap_s)
        if overlap > gap_s - 0.03:
            return True
    return False


@pytest.mark.slow
def test_host_loop_survives_cpu_and_fsync_load(tmp_path: Path) -> None:
    runs, periods, retries = 2, 150, 2
    results, machine_stalls = [], []
    canary_log = tmp_path / "canary.txt"
    canary = subprocess.Popen([sys.executable, "-c", CANARY, str(canary_log)], env=env(), cwd=ROOT)
    try:
        with machine_load(cpu=3, disk_dir=tmp_path / "disk", max_s=120):
            attempt = 0
            while len(results) < runs:
                with Emulator() as emu:
                    run = tmp_path / f"run{attempt}"
                    proc = subprocess.run(
                        [sys.executable, "-c", HOST, emu.path, str(run), str(periods)],
                        capture_output=True, text=True, env=env(), cwd=ROOT, timeout=60,
                    )  # fmt: skip
                attempt += 1
                status = json.loads((run / "status.json").read_text())
                s = status["summary"]
                gap, end = s["max_command_gap_s"], s["max_command_gap_end_s"]
                if gap >= 0.1 and machine_stalled(canary_log, end, gap) and retries > 0:
                    # the machine, not the host: measured again, and said so
                    retries -= 1
                    machine_stalls.append(round(gap, 4))
                    continue
                granted = "SCHED_FIFO" in proc.stderr or "nice -" in proc.stderr
                results.append((proc, status, granted))
    finally:
        canary.kill()
        canary.wait(10)
    if machine_stalls:
        print(f"runs measured again after a machine stall the canary shared: {machine_stalls}")
    for proc, status, granted in results:
        if not granted:
            pytest.skip(f"no real-time priority granted on this machine: {proc.stderr.strip()}")
        s = status["summary"]
        assert status["status"] == "completed", (status["reason"], s)
        # the one episode loop logs sample 0 and then one sample after each of the periods
        assert status["rows"] == periods + 1
        # the board's watchdog deadline, measured by the host itself
        seen = canary_log.read_text() if canary_log.exists() else ""
        assert 0 < s["max_command_gap_s"] < 0.1, (s, {"canary gaps (end, s)": seen})
        assert s["end_sequence"]["exhaust_all"] == s["end_sequence"]["disarm"] == "confirmed"


def test_a_stall_counts_as_the_machines_only_when_the_canary_missed_nearly_all_of_it(
    tmp_path: Path,
) -> None:
    log = tmp_path / "canary.txt"
    log.write_text("10.000000 0.100000\n20.000000 0.040000\n")
    assert machine_stalled(log, gap_end_s=10.010, gap_s=0.105)  # 95 ms of 105 shared
    assert not machine_stalled(log, gap_end_s=10.500, gap_s=0.105)  # another moment
    assert not machine_stalled(log, gap_end_s=20.000, gap_s=0.105)  # the canary ran most of it
    assert not machine_stalled(tmp_path / "none.txt", gap_end_s=10.0, gap_s=0.105)
