"""Calibration recovers known parameters from logs the twin itself wrote.

The logs are the paper's inflate-hold-deflate cycles played on a TwinPlant whose config has
non-default parameters, the sensor's own white noise (0.2 deg) and latency (15 ms, realised by
the plant's sample history, not by the calibration's spline). The model is then exact, so the
only error is the noise: each estimate must lie within 3 of its stated standard deviations of the
truth. That test is only as strong as the stds are small, so each std must also be below a
tolerance that makes the calibration useful: 1 % for E and 2 % for beta (the paper's figure 1 is
read to a few per cent), 25 % for the inflate conductance (the fill takes 2-3 samples of 20 ms,
so it is seen weakly) and 1 ms (1/20 of a period) for the latency.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from twin.calibration import calibrate, fit_percent, load_log
from twin.calibration.synthetic import cycle_record, write_cycle_log
from twin.physics.config import TwinConfig, load_config

NOISE_RAD = math.radians(0.2)
TRUE = {
    "body.youngs_modulus_pa": 80e3,  # default 69e3
    "body.damping_beta_s": 0.018,  # default 0.022
    "pneumatics.inflate_conductance_m3_s_pa": 5e-9,  # default 4e-9
    "sensor.latency_s": 0.015,  # default 0
}
TOL = {  # largest acceptable std, relative (or absolute for the latency [s])
    "body.youngs_modulus_pa": 0.01,
    "body.damping_beta_s": 0.02,
    "pneumatics.inflate_conductance_m3_s_pa": 0.25,
    "sensor.latency_s": 0.001,
}


def _true_config(values: dict[str, float]) -> TwinConfig:
    return TwinConfig().with_overrides(
        values | {"sensor.noise_std_rad": NOISE_RAD, "sensor.seed": 3}
    )


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("cal") / "rig.csv"
    write_cycle_log(_true_config(TRUE), 4, path)
    return path


@pytest.fixture(scope="module")
def result(log_path):
    return calibrate(log_path, TwinConfig(), list(TRUE), n_starts=1, seed=0, workers=2)


def test_recovers_parameters_within_stated_uncertainty(result):
    params = result.parameters()
    for key, true in TRUE.items():
        p = params[key]
        assert p["determined"], key
        section, name = key.split(".")
        assert p["initial"] == getattr(getattr(TwinConfig(), section), name) != true
        assert abs(p["value"] - true) < 3 * p["std"], (key, p, true)
        tol = TOL[key] if key == "sensor.latency_s" else TOL[key] * abs(true)
        assert p["std"] < tol, (key, p["std"], tol)
    assert result.warnings == []


def test_validates_on_held_out_cycles(result):
    assert result.split_index == 301  # 3 of 4 cycles (100 periods each) fit, sample 0 is rest
    assert result.fit_free_run_val_pct >= 90.0
    assert result.fit_free_run_val_pct > result.fit_nominal_val_pct + 10.0
    # the reported fit is the formula on the validation samples of the returned traces
    val = slice(result.split_index, None)
    y, y_hat = result.measured_rad[val], result.calibrated_rad[val]
    want = 100 * (1 - np.linalg.norm(y - y_hat) / np.linalg.norm(y - y.mean()))
    assert result.fit_free_run_val_pct == pytest.approx(want, rel=1e-12)
    assert result.counters["twin_runs"] > 0 and result.counters["periods"] > 0


def test_written_config_reproduces_the_log(result, log_path, tmp_path):
    files = result.write(tmp_path)
    cfg = load_config(files["config"])
    assert cfg == result.config
    for key in TRUE:
        section, name = key.split(".")
        got = getattr(getattr(cfg, section), name)
        if key == "sensor.latency_s":
            assert got == pytest.approx(result.latency_written_s, rel=1e-12)
            assert abs(got - result.values[key]) <= 0.0005 + 1e-12  # half a 1 ms physics step
        else:
            assert got == pytest.approx(result.values[key], rel=1e-12)
    js = json.loads(files["calibration"].read_text())
    assert set(js["parameters"]) == set(TRUE)
    assert set(js["parameters"]["body.youngs_modulus_pa"]) >= {"value", "std", "initial"}
    assert js["config"] == str(files["config"])
    assert result.to_json()["fit_free_run_val_pct"] == js["fit_free_run_val_pct"]
    # the twin built from config.toml alone (its own latency, no calibration code) replays the
    # same cycles and matches the measured log on the held-out ones
    rec = cycle_record(cfg, 4)
    log = load_log(log_path)
    val = slice(result.split_index, None)
    assert fit_percent(log.angle_rad[val], rec.signed_angle_rad[val]) >= 90.0


def test_delay_and_latency_trade_off_exactly_without_pressures(log_path):
    """The plant is time-invariant: a valve delay and a sensor latency shift the angle alike.
    From the angle alone only their sum is determined; the pressure channel separates them."""
    keys = ["pneumatics.valve_delay_s", "sensor.latency_s"]
    blind = calibrate(log_path, TwinConfig(), keys, n_starts=1, use_pressure=False, max_nfev=8)
    pair = [w for w in blind.warnings if all(k in w for k in keys)]
    assert pair, blind.warnings
    assert not any(blind.parameters()[k]["determined"] for k in keys)
    assert abs(blind.identifiability.correlation[0, 1]) > 0.95


@pytest.mark.slow
def test_default_parameters_with_the_honest_warning(tmp_path):
    """All seven default parameters on 6 cycles: the twin's vent (about 15 ms) ends within one
    20 ms sample, so the exhaust conductance and the valve delay are seen only as one dead
    time; the engine must say so and still recover what the data determine."""
    true = TRUE | {
        "body.plate_mass_kg": 0.013,
        "pneumatics.exhaust_conductance_m3_s_pa": 2.5e-9,
        "pneumatics.valve_delay_s": 0.008,
    }
    path = write_cycle_log(_true_config(true), 6, tmp_path / "rig.csv")
    res = calibrate(path, TwinConfig(), None, n_starts=1)
    params = res.parameters()
    assert set(params) == set(true)
    assert any("exhaust_conductance" in w and "valve_delay" in w for w in res.warnings), (
        res.warnings
    )
    for key in ("pneumatics.exhaust_conductance_m3_s_pa", "pneumatics.valve_delay_s"):
        assert not params[key]["determined"]
    for key in ("body.youngs_modulus_pa", "body.plate_mass_kg"):
        p = params[key]
        assert p["determined"] and abs(p["value"] - true[key]) < 3 * p["std"], (key, p)
        assert p["std"] < 0.01 * true[key]
    assert res.fit_free_run_val_pct >= 90.0


@pytest.mark.slow  # two fits on worker processes (22 s beside load 13)
def test_parallel_jacobian_and_seeded_starts_are_deterministic(log_path):
    """Two starts for one seed, Jacobian columns on 2 processes or in this one: the same numbers
    (each replay is deterministic, so the pool may not change them)."""
    keys = ["body.youngs_modulus_pa", "body.damping_beta_s"]
    kw = {"n_starts": 2, "seed": 5, "max_nfev": 4}
    par = calibrate(log_path, TwinConfig(), keys, workers=2, **kw)
    ser = calibrate(log_path, TwinConfig(), keys, workers=1, **kw)
    assert par.values == ser.values
    assert [s["z0"] for s in par.starts] == [s["z0"] for s in ser.starts]
    assert par.starts[0]["z0"] != par.starts[1]["z0"]
