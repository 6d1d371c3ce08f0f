"""Benchmark of a calibration: a 20 s twin-made log (10 paper cycles), 6 parameters.

The time depends on the twin's speed, so the row also gives the number of twin runs and of
control periods simulated, which stay the same when the twin gets faster.

    python -m twin.calibration.bench
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path
from typing import Any

from twin.calibration.engine import calibrate
from twin.calibration.synthetic import write_cycle_log
from twin.physics.config import TwinConfig

# every default parameter but the latency, whose Jacobian column is free: the costly case
BENCH_TRUE = {
    "body.youngs_modulus_pa": 80e3,
    "body.damping_beta_s": 0.018,
    "body.plate_mass_kg": 0.013,
    "pneumatics.inflate_conductance_m3_s_pa": 5e-9,
    "pneumatics.exhaust_conductance_m3_s_pa": 2.5e-9,
    "pneumatics.valve_delay_s": 0.008,
}


def bench_calibration(
    duration_s: float = 20.0, n_starts: int = 1, workers: int = 2, seed: int = 0
) -> dict[str, Any]:
    """Calibrate the 6 ``BENCH_TRUE`` parameters on a ``duration_s`` [s] log; timings [s]."""
    cycles = max(2, round(duration_s / 2.0))
    true = TwinConfig().with_overrides(
        BENCH_TRUE | {"sensor.noise_std_rad": math.radians(0.2), "sensor.seed": 3}
    )
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.csv"
        t0 = time.perf_counter()
        write_cycle_log(true, cycles, path)
        t_log = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = calibrate(
            path, TwinConfig(), list(BENCH_TRUE), n_starts=n_starts, seed=seed, workers=workers
        )
        wall = time.perf_counter() - t0
    c = res.counters
    return {
        "seconds": wall,
        "log_seconds": t_log,
        "twin_runs": c["twin_runs"],
        "periods": c["periods"],
        "residual_calls": c["residual_calls"],
        "jacobian_calls": c["jacobian_calls"],
        "fit_free_run_val_pct": res.fit_free_run_val_pct,
        "log_periods": cycles * 100,
        "warnings": res.warnings,
    }


def run_benchmarks() -> list[dict[str, Any]]:
    """Rows {"name", "value", "unit", "note"} for scripts/bench.py."""
    b = bench_calibration()
    return [
        {
            "name": "calibrate_20s_6p",
            "value": b["seconds"],
            "unit": "s",
            "note": f"{b['twin_runs']} twin runs ({b['periods']} control periods of 20 ms,"
            f" {b['periods'] / b['log_periods']:.1f} log lengths), 1 start, 2 workers;"
            f" free-run fit {b['fit_free_run_val_pct']:.1f} % on held-out cycles",
        },
        {
            "name": "calibrate_twin_run",
            "value": b["seconds"] / max(b["twin_runs"], 1),
            "unit": "s",
            "note": "wall time per twin run in that calibration (2 runs in parallel)",
        },
    ]


if __name__ == "__main__":
    for row in run_benchmarks():
        print(f"{row['name']:<20} {row['value']:9.2f} {row['unit']:<3} {row['note']}")
