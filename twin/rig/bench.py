"""Rig-mode benchmarks over a real pseudo-terminal, the virtual rig in another process.

PYTHONPATH=. python -m twin.rig.bench [--periods 1000] [--plant SPEC]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from twin.plant import InitialState
from twin.rig.host.plant import RigPlant

ROOT = Path(__file__).resolve().parents[2]


def default_plant_spec() -> str:
    """The MuJoCo twin if present, else the tests' first-order fake (a repo checkout)."""
    if importlib.util.find_spec("twin.physics.twin_plant") is not None:
        return "twin"
    return "test_rig_support:FirstOrderPlant"


def _start_emulator(plant: str, extra: list[str]) -> tuple[subprocess.Popen, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(ROOT / "tests"), env.get("PYTHONPATH", "")])
    proc = subprocess.Popen(
        [sys.executable, "-m", "twin.cli", "emulate", "--plant", plant, *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True,
    )  # fmt: skip
    path = proc.stdout.readline().strip()
    if not path.startswith("/dev/"):
        proc.kill()
        raise RuntimeError(f"emulator failed: {proc.stderr.read().strip()}")
    return proc, path


def run_benchmarks(periods: int = 1000, plant: str | None = None) -> list[dict]:
    """Rows {"name", "value", "unit", "note"}: round trips, loop lateness, lost frames."""
    spec = plant or default_plant_spec()
    proc, path = _start_emulator(spec, [])
    rows: list[dict] = []
    try:
        rig = RigPlant(path, max_missing=50)
        try:
            drv = rig.driver
            pings = np.array([drv.ping() for _ in range(200)]) * 1e3
            rows.append(_row("ping_rtt_median", np.median(pings), "ms", "PING->PONG over pty"))
            rows.append(_row("ping_rtt_p99", np.percentile(pings, 99), "ms", "200 pings"))
            rig.reset(InitialState(settle_s=0.2))
            cmd_lat = []
            for k in range(periods):
                states = [3] * 6 if (k // 50) % 2 else [2] * 6
                t0 = time.perf_counter()
                seq = drv.set_valves(states)
                rig._wrote = True  # the command above is this period's
                rig.advance()
                s = drv.latest()
                if s is not None and s.last_host_seq == seq:
                    cmd_lat.append((s.received_s - t0) * 1e3)
            summ = rig.summary()
        finally:
            rig.close()
    finally:
        proc.terminate()
        try:
            proc.wait(60)  # a loaded host may take seconds to end the emulator
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    lat = np.array(cmd_lat) if cmd_lat else np.full(1, np.nan)
    note = f"{periods} periods at 50 Hz, plant {spec}"
    rows += [
        _row("cmd_to_telemetry_median", np.median(lat), "ms",
             "SET_VALVES sent -> first telemetry echoing its seq (includes wait for the"
             " board's 20 ms telemetry slot)"),
        _row("cmd_to_telemetry_p99", np.percentile(lat, 99), "ms", note),
        _row("loop_lateness_median", summ["lateness_median_s"] * 1e3, "ms", note),
        _row("loop_lateness_p99", summ["lateness_p99_s"] * 1e3, "ms", note + "; target < 2 ms"),
        _row("loop_lateness_max", summ["lateness_max_s"] * 1e3, "ms", note),
        _row("overruns", summ["overruns"], "count", note),
        _row("lost_frames", summ["lost_frames"], "count", note + "; target 0"),
        _row("bad_frames", summ["bad_frames"], "count", note),
        _row("stale_samples", summ["stale_samples"], "count", note),
    ]  # fmt: skip
    return rows


def _row(name: str, value: float, unit: str, note: str) -> dict:
    return {"name": name, "value": round(float(value), 4), "unit": unit, "note": note}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m twin.rig.bench")
    ap.add_argument("--periods", type=int, default=1000)
    ap.add_argument("--plant", default=None)
    args = ap.parse_args(argv)
    for row in run_benchmarks(args.periods, args.plant):
        print(json.dumps(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
