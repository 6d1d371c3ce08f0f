"""``twin emulate --firmware`` speed: the firmware image in simavr with the twin behind it.

Rows: board time per wall time when running free (no pacing: how much faster than real time
this machine runs the lockstep of simavr and the twin, and simavr's share of it), and, paced to
the wall clock, the CPU share of one core and the late steps / slips
(twin.rig.board.firmware_emulator defines them). No host is connected (the board's telemetry is
dropped as on a USB port nobody reads); a host at 50 Hz adds a few hundred bytes per second.

    python scripts/bench_firmware_emulate.py [SECONDS]
    scripts/bench.py: SECTIONS["firmware-emulate"]
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twin.rig.board.emulator import EmulatorConfig, open_pty, resolve_plant_factory  # noqa: E402
from twin.rig.board.firmware_emulator import FirmwareRig  # noqa: E402
from twin.rig.board.firmware_sim import IMAGE_SENSORS  # noqa: E402


def _run(seconds: float, pace: bool) -> tuple[dict, float]:
    """(summary, wall seconds spent inside simavr) of one run of ``seconds`` board time."""
    if not IMAGE_SENSORS.exists():
        import subprocess

        subprocess.run(["bash", str(ROOT / "firmware" / "build.sh")], check=True)
    master, slave, _ = open_pty()
    try:
        plant = resolve_plant_factory("twin")()
        rig = FirmwareRig(plant, EmulatorConfig(duration_s=seconds), master, IMAGE_SENSORS,
                          pace=pace, say=lambda s: None)  # fmt: skip
        inner = rig.board.run_to
        spent = [0.0]

        def timed(cycle: int) -> int:
            t = time.perf_counter()
            try:
                return inner(cycle)
            finally:
                spent[0] += time.perf_counter() - t

        rig.board.run_to = timed  # type: ignore[method-assign]
        rig.run()
        return rig.close(), spent[0]
    finally:
        os.close(master)
        os.close(slave)


def run_benchmarks(seconds: float = 5.0) -> list[dict]:
    free, in_sim = _run(seconds, pace=False)
    paced, _ = _run(seconds, pace=True)
    sim_share = in_sim / free["wall_s"]
    return [
        {"name": "firmware in simavr + twin, running free: board time / wall time",
         "value": free["board_per_wall"], "unit": "x",
         "note": f"{seconds:g} s of board time (16 MHz) in 1 ms lockstep steps; simavr"
                 f" {100 * sim_share:.0f} % of the wall time, twin and bridge the rest; CPU"
                 f" {100 * free['cpu_share']:.0f} % of a core"},
        {"name": "firmware in simavr + twin, paced: CPU share of one core",
         "value": round(100 * paced["cpu_share"], 1), "unit": "%",
         "note": f"{seconds:g} s paced; {paced['late_steps']} late steps (> 5 ms behind), max"
                 f" lag {paced['max_lag_s'] * 1e3:.1f} ms, {paced['slips']} slips"},
    ]  # fmt: skip


def main(argv: list[str]) -> int:
    seconds = float(argv[0]) if argv else 5.0
    for r in run_benchmarks(seconds):
        print(f"{r['name']}: {r['value']} {r['unit']}  ({r['note']})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
