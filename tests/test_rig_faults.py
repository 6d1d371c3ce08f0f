"""Fault injection between host and virtual rig: a pty proxy (tests/rig_fault_proxy.py) flips
bits, drops bytes, injects garbage, stalls and cuts the link. Host, proxy and emulator each run in
their own process; every scenario is bounded in time.

Whatever happens: no frame the board accepted differs from one the host sent, the run ends
completed or aborted with a reason, the log holds every row, and the board ends with all valves
exhausted (by the confirmed EXHAUST_ALL + DISARM, or by its watchdog once the cable is cut).
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from test_rig_support import ROOT, TESTS, Emulator, env, wait_for

from twin.rig.protocol.framing import Deframer

pytestmark = (
    pytest.mark.slow
)  # a fault-injecting proxy and a virtual rig in other processes, 15 s runs

HOST = textwrap.dedent(
    """
    import sys
    from test_rig_support import run_valve_schedule
    def valves(k):
        return [1, 3, 3, 3, 3, 3] if k % 50 < 20 else [2, 3, 3, 3, 3, 3]
    run_valve_schedule(sys.argv[1], sys.argv[2], valves, int(sys.argv[3]), max_missing=25)
    """
)

SCENARIOS = {
    # 1.5e-3 flips per byte corrupt ~7 % of the frames: ~75 corrupt frames in 15 s, more than
    # the old lifetime limit of 50, ~10 per 2 s window where 25 are allowed: the run completes
    "noise": (["--flip", "1.5e-3", "--drop", "3e-4", "--garbage", "0.01",
               "--stall-every-s", "0.7", "--stall-ms", "40"], [], 750),
    # a 300 ms stall trips the board's 100 ms watchdog; refusals pile up; the end still holds
    "stall": (["--flip", "1e-3", "--stall-every-s", "2.5", "--stall-ms", "300"],
              ["--watchdog-ms", "100"], 250),
    # the cable is cut: no end sequence can pass; the board's watchdog exhausts the valves
    "cut": (["--garbage", "0.05", "--cut-after-s", "3.0"], ["--watchdog-ms", "100"], 250),
}  # fmt: skip


def _payloads(data: bytes) -> set[str]:
    return {p.hex() for p in Deframer().feed(data)}


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_faulty_link_never_accepts_a_corrupt_command_and_ends_safe(tmp_path: Path, name) -> None:
    proxy_args, emu_args, periods = SCENARIOS[name]
    events, clean, run = tmp_path / "events.jsonl", tmp_path / "host.bin", tmp_path / "run"
    with Emulator(*emu_args, event_log=events) as emu:
        proxy = subprocess.Popen(
            [sys.executable, str(TESTS / "rig_fault_proxy.py"), emu.path, str(clean), "--seed",
             "7", "--max-s", "40", *proxy_args],
            stdout=subprocess.PIPE, text=True, env=env(), cwd=ROOT,
        )  # fmt: skip
        try:
            port = proxy.stdout.readline().strip()
            assert port.startswith("/dev/"), port
            host = subprocess.run(
                [sys.executable, "-c", HOST, port, str(run), str(periods)],
                capture_output=True, text=True, env=env(), cwd=ROOT, timeout=50,
            )  # fmt: skip
            if name == "cut":  # the board notices the silence within its watchdog period
                wait_for(lambda: any(e.get("faults", 0) & 1 for e in emu.events()), 2.0)
            time.sleep(0.1)
        finally:
            if proxy.poll() is None:
                proxy.kill()
            proxy.wait(5)
            proxy.stdout.close()
        ev = emu.events()
    status = json.loads((run / "status.json").read_text())
    rows = (run / "timeseries.csv").read_text().splitlines()[2:]
    # the log: flushed to the last row, ended with a reason
    assert status["status"] in ("completed", "aborted"), status
    assert status["rows"] == len(rows) > 0
    assert all(len(r.split(",")) == len(rows[0].split(",")) for r in rows)
    if status["status"] == "aborted":
        assert status["reason"] and "\n" not in status["reason"]
    # no corrupted command accepted: every CRC-valid frame the board took was sent as such
    accepted = {e["payload"] for e in ev if "payload" in e}
    sent = _payloads(clean.read_bytes())
    assert accepted and accepted <= sent, sorted(accepted - sent)[:3]
    # the board ends with every valve exhausted
    last = [e for e in ev if "state" in e][-1]
    assert last["valves"] == [3] * 6, last
    end = status["summary"]["end_sequence"]
    if name == "cut":
        assert status["status"] == "aborted" and f"rig at {port}" in status["reason"]
        assert "connection lost" in status["reason"] or "write failed" in status["reason"]
        assert last["faults"] & 1  # WATCHDOG: the board exhausted on its own
    else:
        assert end["exhaust_all"] == end["disarm"] == "confirmed", (end, host.stderr)
        assert last["state"] == 0  # DISARMED
    if name == "noise":
        assert status["status"] == "completed", (status["reason"], host.stderr)
        assert status["summary"]["bad_frames"] > 50  # more than the old lifetime limit
    if name == "stall":
        assert status["status"] == "aborted" and "watchdog" in status["reason"].lower()


def test_lost_replies_to_arm_exhaust_and_disarm_are_retried(tmp_path: Path) -> None:
    """The proxy removes the ACK of the ARM, of the final EXHAUST_ALL and of the DISARM (ACKs
    2, 4 and 6 the board sends: the reset's EXHAUST_ALL is the first). Each is resent; the board
    applies ARM twice, which is harmless before the first command (re-arm: all exhausted)."""
    events, clean, run = tmp_path / "events.jsonl", tmp_path / "host.bin", tmp_path / "run"
    with Emulator(event_log=events) as emu:
        proxy = subprocess.Popen(
            [sys.executable, str(TESTS / "rig_fault_proxy.py"), emu.path, str(clean),
             "--max-s", "30", "--eat-board", "0x83:2", "--eat-board", "0x83:4",
             "--eat-board", "0x83:6"],
            stdout=subprocess.PIPE, text=True, env=env(), cwd=ROOT,
        )  # fmt: skip
        try:
            port = proxy.stdout.readline().strip()
            host = subprocess.run([sys.executable, "-c", HOST, port, str(run), "50"],
                                  capture_output=True, text=True, env=env(), cwd=ROOT,
                                  timeout=40)  # fmt: skip
            time.sleep(0.1)
        finally:
            proxy.kill()
            proxy.wait(5)
            proxy.stdout.close()
        ev = emu.events()
    status = json.loads((run / "status.json").read_text())
    assert status["status"] == "completed", (status["reason"], host.stderr)
    rx = [e["rx"] for e in ev if "rx" in e]
    assert rx.count("ARM") == 2 and rx.count("DISARM") == 2 and rx.count("EXHAUST_ALL") == 3
    first_cmd = rx.index("SET_VALVES")
    assert rx[:first_cmd].count("ARM") == 2  # both ARMs before the first command
    end = status["summary"]["end_sequence"]
    assert end["exhaust_all"] == end["disarm"] == "confirmed"
    last = [e for e in ev if "state" in e][-1]
    assert last["state"] == 0 and last["valves"] == [3] * 6
