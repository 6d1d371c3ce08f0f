"""The README's main job as a user runs it: files written, units in headers, JSON on stdout."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import tomllib

import pytest

from twin.experiments.metrics import METRIC_NAMES
from twin.physics.config import load_config, preset


def _twin(*argv, cwd):
    return subprocess.run(
        [sys.executable, "-m", "twin.cli", *argv],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def test_simulate_json_and_run_folder(tmp_path):
    proc = _twin("simulate", "--json", "--no-rrd", "--out", "run1", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert set(METRIC_NAMES) <= set(info["metrics"])
    folder = tmp_path / "run1"
    with (folder / "timeseries.csv").open() as fh:
        assert fh.readline().startswith("# softtwin run; control period 0.02 s")
        header = next(csv.reader(fh))
        rows = list(csv.reader(fh))
    assert header[:6] == [
        "time_s",
        "angle_deg",
        "direction_deg",
        "signed_angle_deg",
        "reference_deg",
        "command_kpa",
    ]
    assert "p0_kpa" in header and "valve5" in header
    assert len(rows) == 5 + 100 + 1
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["metrics"]["swing_deg"] == pytest.approx(info["metrics"]["swing_deg"], rel=1e-12)
    assert load_config(folder / "config.toml") == preset("paper")


def test_simulate_table_mentions_every_metric(tmp_path):
    proc = _twin("simulate", "--no-rrd", "--out", "r", "--length-m", "0.11", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    for name in METRIC_NAMES:
        assert name in proc.stdout
    cfg = tomllib.loads((tmp_path / "r" / "config.toml").read_text())
    assert cfg["body"]["length_m"] == 0.11


def test_model_json_reports_frequencies_beside_references(tmp_path):
    (tmp_path / "robot.toml").write_text("[body]\nn_segments = 10\n")
    proc = _twin("model", "--json", "--config", "robot.toml", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["n_segments"] == 10
    assert abs(r["f1_error_pct"]) < 2.0
    assert r["f1_gravity_mujoco_hz"] < r["f1_mujoco_hz"]
    assert abs(r["static_bend_error_pct"]) < 1.0
    assert r["mass_total_kg"] == pytest.approx(r["mass_body_kg"] + r["mass_plate_kg"], rel=1e-12)


def test_shipped_asset_matches_the_builder():
    from pathlib import Path

    from twin.physics.body import build_mjcf

    asset = Path(__file__).resolve().parents[1] / "assets" / "soft_parallel_robot" / "robot.xml"
    # the shipped robot.xml is the builder's text without its light (scene.xml has the lights)
    built = [
        x for x in build_mjcf(preset("paper")).splitlines() if not x.lstrip().startswith("<light ")
    ]
    assert asset.read_text().splitlines() == built, "run: python scripts/write_asset.py"
