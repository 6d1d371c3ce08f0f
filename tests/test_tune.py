"""``twin tune`` on a small set (2 twins, a dozen evaluations: cheap enough for CI): the result
is re-scored independently, beats open loop on every tuning twin, and the file it writes is
what simulate / robustness take; bad input is one line, exit 2."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from twin.cli.main import main
from twin.experiments.design import ControllerDesign
from twin.experiments.metrics import beats_open_loop
from twin.experiments.robustness import true_angle_run, true_metrics
from twin.experiments.tune import BOUNDS, PID_KEYS, load_tuned, tuning_twins
from twin.physics.config import TwinConfig, preset


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tune")
    buf = io.StringIO()
    args = ["tune", "--twins", "2", "--iterations", "14", "--json", "--out", str(folder)]
    with contextlib.redirect_stdout(buf):
        assert main(args) == 0
    return json.loads(buf.getvalue()), folder


def test_tuning_twins_are_the_nominal_one_then_draws_with_the_realistic_sensor():
    nom = TwinConfig()
    twins = tuning_twins(nom, 3, 100)
    assert twins[0].body == nom.body and twins[0].pneumatics == nom.pneumatics
    assert all(t.sensor == preset("bluetooth").sensor for t in twins)
    assert twins[1].body.youngs_modulus_pa != nom.body.youngs_modulus_pa


def test_the_tuned_pid_rescored_independently_matches_and_beats_open_loop(tuned):
    res, folder = tuned
    p = res["params"]
    assert set(p) == set(PID_KEYS)
    for k, (lo, hi) in BOUNDS.items():
        assert lo <= p[k] <= hi, k
    assert res["evaluations"] <= 14
    # the file round-trips and names the same gains
    assert load_tuned(folder / "tuned_pid.json") == pytest.approx(p, rel=1e-12)
    # re-run the tuned PID on the same twins, built here, and judge it with the margins
    nom = TwinConfig()
    design = ControllerDesign(nom)
    ctrl_p = {**p, "p_max_pa": nom.pneumatics.supply_pressure_pa}
    for i, cfg in enumerate(tuning_twins(nom, 2, 100)):
        row = true_metrics(*true_angle_run(cfg, design.controller("pid", ctrl_p)))
        open_row = true_metrics(*true_angle_run(cfg, design.controller("open", {})))
        assert row["overshoot_deg"] == pytest.approx(res["per_twin"][i]["overshoot_deg"], abs=1e-9)
        assert all(beats_open_loop(row, open_row).values()), (i, row, open_row)
        assert not row["limit_cycle"]


def test_the_tuned_file_feeds_simulate_and_robustness(tuned, tmp_path, capsys):
    _res, folder = tuned
    f = str(folder / "tuned_pid.json")
    out = tmp_path / "rb"
    args = ["robustness", "--draws", "1", "--no-pid", "--json", "--no-rrd", "--workers", "1"]
    assert main([*args, "--pid-tuned", f, "--out", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert "pid_tuned" in info["summary"]
    assert info["controllers"]["pid_tuned"]["params"]["k1"] == pytest.approx(load_tuned(f)["k1"])
    sim = tmp_path / "sim"
    a = ["simulate", "--controller", "pid", "--pid-tuned", f, "--json", "--no-rrd"]
    assert main([*a, "--out", str(sim)]) == 0
    info = json.loads(capsys.readouterr().out)
    params = info["controller_design"]["params"]
    assert params["k2"] == pytest.approx(load_tuned(f)["k2"], rel=1e-12)
    assert np.isfinite(info["metrics"]["overshoot_deg"])


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["tune", "--twins", "0"], "--twins"),
        (["tune", "--iterations", "0"], "--iterations"),
        (["simulate", "--controller", "pid", "--pid-tuned", "/nonexistent/t.json"], "--pid-tuned"),
    ],
)
def test_bad_input_is_one_line_exit_2(args, needle, capsys, tmp_path):
    assert main([*args, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_a_file_with_gains_out_of_range_is_refused(tmp_path):
    good = {"format": "softtwin-tuned-controller-1", "params": dict.fromkeys(PID_KEYS, 1.0)}
    (tmp_path / "ok.json").write_text(json.dumps(good))
    assert load_tuned(tmp_path / "ok.json")["k1"] == 1.0
    bad = {**good, "params": {**good["params"], "k1": -3.0}}
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    from twin.physics.config import ConfigError

    with pytest.raises(ConfigError, match=r"k1 = -3\.0; allowed"):
        load_tuned(tmp_path / "bad.json")
