"""Rig mode under load: `twin simulate/identify/compare --rig` against `twin emulate` while three
CPU-bound processes and an fsyncing disk writer run beside them (scripts/machine_load.py).

    python scripts/rig_load.py [--runs 2] [--commands simulate,identify,compare] [--out DIR]

Prints one line per run (status, worst host command gap, lateness p99) and the aborts out of
runs; every process it starts is ended by PID.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine_load import machine_load  # scripts/machine_load.py

ARGS = {
    "simulate": ["simulate", "--no-rrd", "--json"],
    "identify": ["identify", "--no-rrd", "--json"],
    "compare": ["compare", "--no-rrd", "--json"],
}


def start_emulator(out: Path, extra: list[str]) -> tuple[subprocess.Popen, str]:
    log = out / "emulator.out"
    fh = log.open("w")
    proc = subprocess.Popen([sys.executable, "-m", "twin.cli", "emulate", *extra],
                            stdout=fh, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        lines = log.read_text().splitlines()
        if lines and lines[0].startswith("/dev/"):
            return proc, lines[0].strip()
        time.sleep(0.05)
    proc.kill()
    raise RuntimeError(f"emulator did not start: {log.read_text()}")


def statuses(folder: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(folder.rglob("rig_status.json"))]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--commands", default="simulate,identify,compare")
    ap.add_argument("--cpu", type=int, default=3)
    ap.add_argument("--out", default=None)
    ap.add_argument("--emulate-args", default="", help="extra `twin emulate` arguments")
    a = ap.parse_args(argv)
    out = Path(a.out or tempfile.mkdtemp(prefix="rig_load_"))
    out.mkdir(parents=True, exist_ok=True)
    aborted = total = 0
    gaps: list[float] = []
    p99s: list[float] = []
    with machine_load(a.cpu, out / "disk", max_s=3600) as pids:
        print(f"load PIDs {pids}; output in {out}", flush=True)
        for name in a.commands.split(","):
            for i in range(a.runs):
                folder = out / f"{name}-{i}"
                emu, port = start_emulator(out, a.emulate_args.split())
                try:
                    t0 = time.monotonic()
                    proc = subprocess.run(
                        [sys.executable, "-m", "twin.cli", *ARGS[name], "--rig", port,
                         "--out", str(folder)],
                        capture_output=True, text=True, timeout=1800,
                    )  # fmt: skip
                    wall = time.monotonic() - t0
                finally:
                    emu.terminate()
                    emu.wait(10)
                for st in statuses(folder) or [{"status": "missing", "reason": proc.stderr[-300:]}]:
                    total += 1
                    s = st.get("summary") or {}
                    gap, p99 = s.get("max_command_gap_s", float("nan")), s.get("lateness_p99_s")
                    if st["status"] != "completed":
                        aborted += 1
                    else:
                        gaps.append(gap)
                        p99s.append(p99)
                    print(f"{name} #{i}: rc {proc.returncode} {st['status']}"
                          f" {st.get('reason') or ''} worst host gap {gap * 1e3:.1f} ms,"
                          f" lateness p99 {(p99 or 0) * 1e3:.2f} ms, wall {wall:.0f} s",
                          flush=True)  # fmt: skip
    if gaps:
        print(f"worst host command gap {max(gaps) * 1e3:.1f} ms; lateness p99 max"
              f" {max(p99s) * 1e3:.2f} ms")  # fmt: skip
    print(f"aborted {aborted} of {total} rig runs")
    return 0 if aborted == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
