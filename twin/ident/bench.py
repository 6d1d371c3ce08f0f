"""Timing of the identification hot paths (time.perf_counter, median over repeats)."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from statistics import median
from typing import Any

import numpy as np

from controllers.arx_model import ArxModel
from twin.ident.data import IdentData, from_arrays, split
from twin.ident.fit import fit_arx
from twin.ident.select import grid_search
from twin.ident.simulate import simulate


def _median_s(fn: Callable[[], Any], repeats: int) -> float:
    fn()  # warm-up: imports, allocator, BLAS threads
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return median(times)


def bench_data(samples: int = 100_000, seed: int = 0) -> IdentData:
    """A 3rd-order ARX (softtwin-like scale: rad per Pa) driven by a PRBS, with equation noise."""
    rng = np.random.default_rng(seed)
    true = ArxModel(A=[2.2, -1.67, 0.44], B=[3e-6, 2e-6, 1e-6], dt=0.02)
    u = np.repeat(rng.integers(0, 2, samples // 5 + 1) * 30e3 + 5e3, 5)[:samples].astype(float)
    y = simulate(true, u, np.zeros(samples)) + 1e-4 * rng.standard_normal(samples)
    return from_arrays(None, u, y, dt=0.02)


def run_benchmarks(samples: int = 100_000, repeats: int = 15) -> list[dict[str, Any]]:
    """Rows {"name", "value", "unit", "note"}: a 3rd-order fit and a 36-structure grid search."""
    data = bench_data(samples)
    t_fit = _median_s(lambda: fit_arx(data, 3, 3, 0, "ls", None), repeats)
    t_iv = _median_s(lambda: fit_arx(data, 3, 3, 0, "iv", None), max(3, repeats // 3))
    est, val = split(data, 0.3)
    t_grid = _median_s(lambda: grid_search(est, val, range(1, 7), range(1, 7), 0, "ls", None), 3)
    # OpenBLAS threads spin against other processes on a 2-core machine: say how busy it was.
    load = f"load average {os.getloadavg()[0]:.2f}, OPENBLAS_NUM_THREADS="
    load += os.environ.get("OPENBLAS_NUM_THREADS", "unset")
    return [
        {
            "name": "arx_fit_ls_3_3",
            "value": t_fit * 1e3,
            "unit": "ms",
            "note": f"n=3, m=3 QR least squares + covariance, {samples} samples,"
            f" median of {repeats}; target < 20 ms; {load}",
        },
        {
            "name": "arx_fit_iv_3_3",
            "value": t_iv * 1e3,
            "unit": "ms",
            "note": f"n=3, m=3 LS + 2 IV refinements, {samples} samples; {load}",
        },
        {
            "name": "order_grid_36",
            "value": t_grid * 1e3,
            "unit": "ms",
            "note": f"n, m in 1..6 (36 fits + full evaluation incl. free-run on 70/30 split of"
            f" {samples} samples), median of 3; {load}",
        },
    ]


if __name__ == "__main__":
    for row in run_benchmarks():
        print(f"{row['name']:<18} {row['value']:9.2f} {row['unit']:<3} {row['note']}")
