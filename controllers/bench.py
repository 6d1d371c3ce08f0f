"""Micro-benchmarks of one controller step (target: SMC step under 10 us in CPython).

``run_benchmarks()`` returns rows {"name", "value", "unit", "note"}: the median over
``n_batches`` batches of the mean time of one ``step`` call in a batch of ``batch`` calls, for
the SMC (3rd-order ARX, m = 3, as identified in the paper), the PID and the open loop. The
inputs are plain Python floats as a plant would deliver them.
Imports numpy and the standard library only.
"""

from __future__ import annotations

import math
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np

from controllers.arx_model import ArxModel
from controllers.impedance import ImpedanceSpec
from controllers.open_loop import OpenLoop, OpenLoopParams
from controllers.pid import PidController, PidParams
from controllers.smc import SmcController, SmcParams

DT = 0.02


def bench_model() -> ArxModel:
    """A stable, minimum-phase 3rd-order ARX model in SI (rad, Pa) for the benchmarks."""
    den = np.polymul([1.0, -2 * 0.95 * math.cos(0.25), 0.95**2], [1.0, -0.6])
    return ArxModel(A=-den[1:], B=np.array([2e-7, 1e-7, 0.5e-7]), dt=DT, residual_bound=1e-4)


def _time_steps(step: Callable[[float, float], float], n_batches: int, batch: int) -> float:
    """Median over batches of the mean step time [us]."""
    thetas = [0.3 * math.cos(0.05 * i) for i in range(batch)]
    per_batch = []
    for _ in range(n_batches):
        t0 = time.perf_counter_ns()
        for th in thetas:
            step(th, 0.0)
        per_batch.append((time.perf_counter_ns() - t0) / batch / 1e3)
    return statistics.median(per_batch)


def run_benchmarks(n_batches: int = 200, batch: int = 100) -> list[dict]:
    """Rows {"name", "value", "unit", "note"} with the step times [us] of each controller."""
    note = (
        f"median of {n_batches} batches x {batch} steps; Python {platform.python_version()}"
        f" on {platform.machine()}"
    )
    smc = SmcController(bench_model(), ImpedanceSpec(1.0, 20.0, 500.0), SmcParams())
    smc.reset(0.3, 0.0)
    pid = PidController(PidParams(dt=DT, k1=1.5, k2=0.5, gain_pa_per_rad_s=2e4, epsilon_rad_s=0.05))
    pid.reset(0.3)
    ol = OpenLoop(OpenLoopParams(dt=DT))
    ol.reset(0.3)
    rows = []
    for name, ctl, extra in (
        ("smc_step", smc, "ARX n=3 m=3"),
        ("pid_step", pid, "deadband + brake-only"),
        ("open_loop_step", ol, "input checks only"),
    ):
        us = _time_steps(ctl.step, n_batches, batch)
        rows.append({"name": name, "value": us, "unit": "us", "note": f"{extra}; {note}"})
    return rows


if __name__ == "__main__":
    for row in run_benchmarks():
        print(f"{row['name']:16s} {row['value']:8.3f} {row['unit']}  ({row['note']})")
