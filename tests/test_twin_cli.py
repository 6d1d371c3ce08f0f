"""The README's main job as a user runs it: files written, units in headers, JSON on stdout."""

from __future__ import annotations

import csv
import json
import math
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
    ref = [float(r[header.index("reference_deg")]) for r in rows]
    assert all(math.isnan(x) for x in ref)  # open loop: no controller, no setpoint
    assert "impedance_reference_deg" not in header
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["metrics"]["swing_deg"] == pytest.approx(info["metrics"]["swing_deg"], rel=1e-12)
    assert load_config(folder / "config.toml") == preset("paper")


def test_a_closed_loops_csv_holds_its_setpoint_and_the_eq7_target(tmp_path):
    """reference_deg: the setpoint from the release on (NaN before: nothing regulates);
    impedance_reference_deg: the eq. 7 target, which must obey the discrete impedance recurrence
    c1 e(k-1) + c2 e(k) + c3 e(k+1) = 0 (Khan and Li eq. 7) from the release on."""
    m, b, k_bar, T = 1.0, 35.0, 500.0, 0.02
    proc = _twin("simulate", "--controller", "smc", "--m", str(m), "--b", str(b), "--k",
                 str(k_bar), "--json", "--no-rrd", "--out", "r", cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    with (tmp_path / "r" / "timeseries.csv").open() as fh:
        k0 = int(fh.readline().rsplit("release sample", 1)[1])
        header = next(csv.reader(fh))
        rows = [[float(x) for x in r] for r in csv.reader(fh)]
    ref = [r[header.index("reference_deg")] for r in rows]
    assert all(math.isnan(x) for x in ref[:k0]) and all(x == 0.0 for x in ref[k0:])
    e = [r[header.index("impedance_reference_deg")] for r in rows]
    assert e[k0] == pytest.approx(rows[k0][header.index("signed_angle_deg")], abs=1e-6)
    c1, c2, c3 = m / T**2, -2 * m / T**2 - b / T, m / T**2 + b / T + k_bar
    for k in range(k0 + 1, len(e) - 1):
        assert c1 * e[k - 1] + c2 * e[k] + c3 * e[k + 1] == pytest.approx(0.0, abs=1e-5 * c3)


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
