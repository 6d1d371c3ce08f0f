"""Benchmarks of the Rerun layer: what recording a run costs (``scripts/bench.py viz``)."""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from twin.experiments.runlog import RunRecord
from twin.viz import record_run


# --- benchmark -----------------------------------------------------------------------------------
def _synthetic_run(T: int = 250, n_disks: int = 11, dt: float = 0.02) -> RunRecord:
    """A plausible run (damped bending oscillation after release) with body poses."""
    t = np.arange(T) * dt
    signed = np.deg2rad(8.0) * np.exp(-t / 1.5) * np.cos(2 * np.pi * 1.2 * t)
    ang, dirn = np.abs(signed), np.where(signed >= 0, np.pi, 0.0)
    seg, nb = 0.01, n_disks + 1
    tilt = signed[:, None] * (np.arange(nb) / (nb - 1))[None, :]  # bends in the x-z plane
    pos = np.zeros((T, nb, 3))
    pos[..., 0] = -np.sin(tilt) * seg * np.arange(nb)
    pos[..., 2] = np.cos(tilt) * seg * np.arange(nb)
    quat = np.zeros((T, nb, 4))
    quat[..., 0], quat[..., 2] = np.cos(tilt / 2), -np.sin(tilt / 2)
    p = np.zeros((T, 6))
    p[:, 0] = 60e3 * np.exp(-t / 0.5)
    geom = {"disk_radius_m": 0.03, "segment_length_m": seg, "chamber_radius_m": 0.02,
            "chamber_azimuth_rad": list(np.arange(6) * np.pi / 3), "plate_radius_m": 0.04,
            "plate_thickness_m": 0.005, "n_disks": n_disks}  # fmt: skip
    return RunRecord(
        dt=dt, chamber=0, t_s=t, angle_rad=ang, direction_rad=dirn, signed_angle_rad=signed,
        reference_rad=np.zeros(T), command_pa=-p[:, 0], pressure_pa=p,
        valve_state=np.full((T, 6), 2, np.int8), fresh=np.ones(T, bool), sample_age_s=np.zeros(T),
        release_index=T // 10, impedance_reference_rad=0.9 * signed,
        controller_signals={"smc_s": np.sin(t), "smc_dhat_rad": 0.01 * np.cos(t)},
        body_pos=pos, body_quat=quat, body_names=[f"disk{i}" for i in range(n_disks)] + ["plate"],
        events=[(t[T // 10], "release chamber 0")], meta={"geometry": geom, "p_max_pa": 100e3},
    )  # fmt: skip


def _import_time_s(module: str, repeats: int) -> float:
    """Median wall time [s] of ``python -c "import numpy, <module>"`` minus ``import numpy``."""

    def once(code: str) -> float:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "CI": "1"})
        return time.perf_counter() - t0

    base = statistics.median(once("import numpy") for _ in range(repeats))
    return statistics.median(once(f"import numpy, {module}") for _ in range(repeats)) - base


def run_benchmarks(repeats: int = 7, *, import_time: bool = True) -> list[dict]:
    """Time ``record_run`` on a synthetic 5 s run at 50 Hz with 12 bodies (median of repeats),
    and (``import_time``) the one-off cost of importing Rerun in a fresh process."""
    run = _synthetic_run(T=250, n_disks=11)
    times, size = [], 0
    with tempfile.TemporaryDirectory() as d:
        record_run(Path(d) / "warmup.rrd", run, name="bench")
        for k in range(repeats):
            t0 = time.perf_counter()
            size = record_run(Path(d) / f"run{k}.rrd", run, name="bench").stat().st_size
            times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    note = f"synthetic 5 s run, 250 samples at 50 Hz, 12 bodies, median of {repeats}"
    share = "record_run time / 0.3 s, a typical simulation time of such a run"
    row = lambda name, value, unit, note: {"name": name, "value": value, "unit": unit, "note": note}  # noqa: E731
    rows = [
        row("viz.record_run_5s_12bodies", round(med * 1e3, 2), "ms", note),
        row("viz.record_run_share_of_0.3s_sim", round(100 * med / 0.3, 1), "%", share),
        row("viz.record_run_rrd_size", round(size / 1024, 1), "KiB", note),
    ]
    if import_time:
        dt = _import_time_s("twin.viz", max(3, repeats // 2))
        what = "one-off per process: import twin.viz (rerun, pyarrow) beyond numpy"
        rows.append(row("viz.import_time", round(dt * 1e3, 1), "ms", what))
    return rows
