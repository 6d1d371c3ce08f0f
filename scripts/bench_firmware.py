"""Firmware benchmarks on the real chip's instruction timing: the timing image
(firmware/timing/timing_main.cpp) runs in simavr as an ATmega2560 at 16 MHz and counts CPU
cycles with Timer1; rows in microseconds at 16 MHz, plus flash and RAM use of the sketch; and
the sketch itself in a closed loop (``--loop``): ``twin emulate --firmware`` with the default
(tracking) SMC on the board (``twin simulate --rig PORT --on-board``), the bridge timing the
sketch's marker pins cycle by cycle (fw_bridge.c on_markers): the loop's worst pass, the regulator
tick's worst duration and period, TX frames dropped. Cycle counts are board time: the machine's
load does not change them (it slips the emulator's clock, reported beside).

    python scripts/bench_firmware.py        # prints the rows
    python scripts/bench_firmware.py --loop # also the closed loop through the sketch
    scripts/bench.py: SECTIONS["firmware"] = "bench_firmware" (module run_benchmarks())

Builds with firmware/build.sh when build/ is missing. Cycle counts are deterministic (simavr is
cycle-accurate for the AVR core; the UART is not timed here, see the tx row).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "firmware" / "build"
F_CPU = 16e6
PERIOD_S = 0.02
BAUD = 115200
FLASH, RAM = 262144, 8192
ANSI = re.compile(r"\x1b\[[0-9;]*m")


def ensure_build() -> None:
    """Run firmware/build.sh unless its outputs exist."""
    if not (BUILD / "softtwin_timing.elf").exists() or not (BUILD / "softtwin_rig.elf").exists():
        subprocess.run(["bash", str(ROOT / "firmware" / "build.sh")], check=True)


def run_timing(timeout_s: float = 120.0) -> dict[str, list[int]]:
    """Run the timing image in simavr: {name: [min, max, mean, n]} in cycles, plus
    tx_bytes_per_period [bytes], state [state, faults] and u_bits (the 200 SMC commands of the
    timed loop as float32 bit patterns)."""
    ensure_build()
    simavr = shutil.which("simavr")
    if simavr is None:
        raise RuntimeError("simavr = not found; allowed: installed (firmware/build.sh does it)")
    cmd = [simavr, "-m", "atmega2560", "-f", str(int(F_CPU)), str(BUILD / "softtwin_timing.elf")]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    out: dict[str, list[int]] = {"u_bits": []}
    for raw in (run.stdout + run.stderr).splitlines():
        line = ANSI.sub("", raw).strip().rstrip(".")
        parts = line.split()
        if len(parts) == 2 and parts[0] == "u":
            out["u_bits"].append(int(parts[1], 16))  # SMC commands as float32 bits
        elif len(parts) >= 2 and all(p.isdigit() for p in parts[1:]):
            out[parts[0]] = [int(p) for p in parts[1:]]
    if "done" not in (run.stdout + run.stderr) or "smc_step" not in out:
        raise RuntimeError(f"simavr timing run incomplete: {run.stdout[-400:]}{run.stderr[-400:]}")
    return out


def sizes() -> tuple[int, int]:
    """(flash, static RAM) bytes of build/softtwin_rig.elf from avr-size (text+data, data+bss)."""
    ensure_build()
    res = subprocess.run(["avr-size", "-B", str(BUILD / "softtwin_rig.elf")],
                         capture_output=True, text=True, check=True)  # fmt: skip
    text, data, bss = (int(v) for v in res.stdout.splitlines()[-1].split()[:3])
    return text + data, data + bss


def run_benchmarks() -> list[dict]:
    t = run_timing()
    us = lambda c: c / F_CPU * 1e6  # noqa: E731
    rows = []
    labels = {
        "smc_step": "SMC step on board (n=2, m=2, input delay 1), float32",
        "smc_steps_step": "SMC step on board, robust steps without reference model, float32",
        "smc_robust_step": "SMC step on board, default robust (reference model), float32",
        "pid_step": "PID-with-deadband step on board, float32",
        "track_step": "tracking SMC feedback step on board (the default), float32",
        "poll_step": "poll() of a control tick: robust SMC step, regulator, TELEMETRY + STATUS",
        "period": "whole control period: CTRL_REF + sensor line parsed, pressures, tick poll()",
        "poll_idle": "poll() between ticks (safety checks, regulator)",
        "regulator_tick": "Core::tick, two chambers regulated (the sketch's Timer3 work)",
    }
    for key, label in labels.items():
        lo, hi, mean, n = t[key]
        share = 100 * us(hi) * 1e-6 / PERIOD_S
        note = f"{mean} cycles; min {us(lo):.0f} max {us(hi):.0f} us over {n}; max = {share:.1f} %"
        rows.append({"name": f"{label} (mean)", "value": round(us(mean), 1), "unit": "us @16MHz",
                     "note": note + " of the 20 ms period"})  # fmt: skip
    tx = t["tx_bytes_per_period"][0]
    rows.append({"name": "board -> host bytes per control period", "value": tx, "unit": "B",
                 "note": f"{tx * 10 / BAUD * 1e3:.2f} ms of the UART at {BAUD} baud (8N1),"
                         " sent by interrupt beside the loop"})  # fmt: skip
    flash, ram = sizes()
    rows.append({"name": "sketch flash (text + data)", "value": flash, "unit": "B",
                 "note": f"{100 * flash / FLASH:.1f} % of 256 KiB (limit 75 %)"})  # fmt: skip
    note = f"{100 * ram / RAM:.1f} % of 8 KiB (limit 75 %); stack not included"
    rows.append({"name": "sketch static RAM (data + bss)", "value": ram, "unit": "B", "note": note})
    return rows


def run_loop(timeout_s: float = 600.0) -> dict[str, int | float]:
    """The sketch in simavr under a closed loop with the default (tracking) SMC on the board: the
    emulator's summary (``FirmwareRig.summary``: *_cycles, tx_frames_dropped, slips, ...)."""
    import json
    import os
    import signal
    import tempfile
    import time

    ensure_build()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    py = [sys.executable, "-m", "twin.cli"]
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        events = t / "events.jsonl"
        out = (t / "emu.out").open("w")
        argv = [*py, "emulate", "--firmware", "--event-log", str(events)]
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.DEVNULL, env=env, cwd=tmp)
        try:
            deadline = time.monotonic() + timeout_s
            while not (t / "emu.out").read_text().startswith("/dev/"):
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError("twin emulate --firmware did not start")
                time.sleep(0.05)
            port = (t / "emu.out").read_text().split()[0]
            subprocess.run([*py, "simulate", "--rig", port, "--controller", "smc",
                            "--on-board", "--json", "--no-rrd", "--out", "rig"],
                           capture_output=True, env=env, cwd=tmp, timeout=timeout_s,
                           check=True)  # fmt: skip
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.wait(60)
        return json.loads(events.read_text().splitlines()[-1])["summary"]


def loop_rows(s: dict) -> list[dict]:
    us = lambda c: c / F_CPU * 1e6  # noqa: E731
    health = (f"board {s['board_s']:.1f} s, {s['slips']} emulator clock slips (board time:"
              " cycle counts unaffected)")  # fmt: skip
    return [
        {"name": "sketch loop() worst pass, closed loop with the SMC on the board",
         "value": round(us(s["loop_max_cycles"])), "unit": "us @16MHz",
         "note": f"{s['loop_max_cycles']} cycles over {s['loop_passes']} passes; {health}"},
        {"name": "regulator tick worst duration (ADC scan + regulation, interrupts on)",
         "value": round(us(s["tick_max_cycles"])), "unit": "us @16MHz",
         "note": f"{s['ticks']} ticks; the worst interval between two: "
                 f"{us(s['tick_gap_max_cycles']):.0f} us (nominal 500)"},
        {"name": "TX frames dropped by the ring buffer", "value": s["tx_frames_dropped"],
         "unit": "frames", "note": f"host bytes out {s['host_tx_bytes']}"},
    ]  # fmt: skip


def main() -> int:
    rows = run_benchmarks()
    if "--loop" in sys.argv[1:]:
        rows += loop_rows(run_loop())
    for r in rows:
        print(f"{r['name']}: {r['value']} {r['unit']}  ({r['note']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
