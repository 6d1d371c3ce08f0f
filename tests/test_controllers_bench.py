"""Benchmark rows (controllers.bench) are well formed and the SMC step is fast enough."""

from __future__ import annotations

import math

from controllers.bench import run_benchmarks


def test_benchmark_rows() -> None:
    rows = run_benchmarks(n_batches=30, batch=50)
    assert [r["name"] for r in rows] == ["smc_step", "pid_step", "open_loop_step"]
    for r in rows:
        assert set(r) == {"name", "value", "unit", "note"} and r["unit"] == "us"
        assert math.isfinite(r["value"]) and r["value"] > 0
    smc = rows[0]["value"]
    assert smc < 20.0, f"SMC step {smc:.2f} us; target < 10 us (20 us allowed for slow hosts)"
