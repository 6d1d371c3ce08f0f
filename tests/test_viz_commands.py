"""Recordings written by the commands themselves, read back and compared with their CSVs."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
from rerun.chunk import RrdReader

from tests.test_viz import csv_column, read, series


def _twin(*argv, cwd):
    proc = subprocess.run([sys.executable, "-m", "twin.cli", *argv], capture_output=True,
                          text=True, cwd=cwd, timeout=600, env=_env())  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return proc


def _env():
    import os

    return {**os.environ, "RERUN_STRICT": "1", "CI": "1", "MPLBACKEND": "Agg"}


def test_simulate_recording_matches_its_csv(tmp_path):
    _twin("simulate", "--out", "run", cwd=tmp_path)
    folder = tmp_path / "run"
    ents = read(folder / "run.rrd")
    t, angle = series(ents["/plots/angle_deg/open"], "Scalars:scalars")
    np.testing.assert_allclose(t, csv_column(folder / "timeseries.csv", "time_s"), atol=1e-9)
    np.testing.assert_allclose(np.ravel(angle), csv_column(folder / "timeseries.csv", "angle_deg"),
                               rtol=0, atol=1e-6)  # fmt: skip
    assert "/world/open/disks" in ents and "/world/open/tip_trace" in ents
    assert len(RrdReader(folder / "run.rrd").blueprints()) == 1


def test_trajectory_writes_png_metrics_and_both_runs(tmp_path):
    proc = _twin("trajectory", "--json", "--out", "traj", "--chambers", "0", "3", cwd=tmp_path)
    summary = json.loads(proc.stdout)
    folder = tmp_path / "traj"
    assert (folder / "trajectory.png").stat().st_size > 10_000
    assert set(summary["runs"]) == {"open loop", "SMC m=1, b=25, k=500"}
    for rows in summary["runs"].values():
        assert [r["chamber"] for r in rows] == [0, 3]
        for r in rows:
            assert 20 < r["release_angle_deg"] < 50  # each release starts from a real bend
    # impedance control acts in the bending plane of each released chamber: less overshoot
    for open_row, smc_row in zip(*summary["runs"].values(), strict=True):
        assert smc_row["overshoot_deg"] < 0.5 * open_row["overshoot_deg"], (open_row, smc_row)
    ents = read(folder / "run.rrd")
    assert {"/world/open_loop/tip_trace", "/world/SMC_m_1__b_25__k_500/tip_trace"} <= set(ents)
