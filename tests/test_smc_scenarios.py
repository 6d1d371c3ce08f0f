"""Issue 10 on the converged twin: the default SMC designed ONCE on the nominal twin, run on
perturbed plants (metrics on the TRUE plate angle, not the sensor's), and figure 7's sweeps.

"Beats open loop" = overshoot and 2 % settling 20 % below open loop's, residual vibration at
most half of it (``twin.experiments.metrics.beats_open_loop``), each against the open loop on
the same plant; no limit cycle = the true angle stays within +-0.5 deg over the last second and
the valves rest. The design knows the sensor it reads (its age and noise: the bluetooth
scenario's controller is told the HC-05 link's). Thresholds are the issues' (10, 20).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from twin.experiments import jobs
from twin.experiments.design import ControllerDesign
from twin.experiments.metrics import deactuation_metrics
from twin.experiments.robustness import (
    SCENARIOS,
    beats,
    scenario_config,
    true_angle_run,
    true_metrics,
)
from twin.physics.config import TwinConfig

NOMINAL = TwinConfig()
SMC = {"m": 1.0, "k_bar": 500.0}


@pytest.fixture(scope="module")
def model():
    return jobs.design(NOMINAL, True, False)[0]


def _run(cfg, kind, params, model):
    if kind == "smc":  # the sensor the controller will read, as a user designing for it knows
        params = {
            **params,
            "sensor_latency_s": cfg.sensor.latency_s,
            "sensor_noise_std_rad": cfg.sensor.noise_std_rad,
        }
    ctrl = ControllerDesign(NOMINAL, model=model).controller(kind, params)
    return true_metrics(*true_angle_run(cfg, ctrl))


@pytest.fixture(scope="module")
def table(model):
    out = {}
    for name, spec in SCENARIOS.items():
        cfg = scenario_config(NOMINAL, spec)
        out[name] = {"open": _run(cfg, "open", {}, model)}
        for b in (20.0, 25.0):
            out[name][f"smc_b{b:g}"] = _run(cfg, "smc", {**SMC, "b": b}, model)
    return out


@pytest.mark.parametrize("label", ["smc_b20", "smc_b25"])
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_default_smc_beats_open_loop_and_comes_to_rest(table, scenario, label):
    row, open_row = table[scenario][label], table[scenario]["open"]
    assert all(beats(row, open_row).values()), (row, open_row)
    assert row["last_s_max_abs_deg"] <= 0.5
    assert row["switches_per_s_last_s"] <= 5.0  # the valves have stopped switching


@pytest.fixture(scope="module")
def sweeps(model):
    base = {**SMC, "b": 20.0}
    js = jobs.sweep_jobs(NOMINAL, "b", [10, 15, 20, 25, 30], model, base)
    js += jobs.sweep_jobs(NOMINAL, "m", [0.5, 1, 2, 3, 4], model, base)
    js += jobs.sweep_jobs(NOMINAL, "k", [250, 500, 750, 1000], model, base)
    runs = jobs.run_all(js)
    targets = {
        k: deactuation_metrics(r.t_s, r.impedance_reference_rad, r.release_index)
        for k, r in runs.items()
    }
    return jobs.metrics_of(runs), targets


def test_every_figure7_value_follows_eq7_within_1_deg(sweeps):
    # issue 20: the released robot moves as eq. 7 says, over the first second (true angle =
    # the recorded one: the nominal twin's sensor is ideal)
    for name, mt in sweeps[0].items():
        assert mt["impedance_tracking_rms_deg"] <= 1.0, name
        assert not mt["limit_cycle"]["limit_cycle"], name


def test_every_figure7_value_settles_about_when_its_target_does(sweeps):
    # the target itself sets the settling time (m = 4 settles after 1.02 s); the robot within
    # 0.25 s of it, and inside the 2 s record
    for name, mt in sweeps[0].items():
        target = sweeps[1][name]["settling_time_s"]
        assert mt["settling_time_s"] is not None, name
        assert mt["settling_time_s"] <= target + 0.25, (name, mt["settling_time_s"], target)


def test_larger_b_less_overshoot(sweeps):
    os_ = [sweeps[0][f"smc_b{b}"]["overshoot_deg"] for b in (10, 15, 20, 25, 30)]
    assert all(a > b for a, b in itertools.pairwise(os_))


def test_larger_m_slower_settling_and_larger_amplitude(sweeps):
    ms = ("0.5", "1", "2", "3", "4")
    ts = [sweeps[0][f"smc_m{m}"]["settling_time_s"] for m in ms]
    swing = [sweeps[0][f"smc_m{m}"]["swing_deg"] for m in ms]
    assert all(a < b for a, b in itertools.pairwise(ts))
    assert all(a < b for a, b in itertools.pairwise(swing))


def test_larger_k_bar_larger_amplitude(sweeps):
    # figure 7's trend over the whole grid (the robust SMC lost it above 500: a strict xfail)
    swing = [sweeps[0][f"smc_k{k}"]["swing_deg"] for k in (250, 500, 750, 1000)]
    assert all(a < b for a, b in itertools.pairwise(swing)), swing


def test_overshoot_follows_the_target_within_1_deg(sweeps):
    for name, mt in sweeps[0].items():
        target = sweeps[1][name]["overshoot_deg"]
        assert math.isclose(mt["overshoot_deg"], target, abs_tol=1.0), (name, mt, target)
        assert np.isfinite(mt["swing_deg"])


@pytest.mark.slow
def test_the_hold_corrects_a_softer_robots_tracking(model):
    # E -20 %: the hold reads a robot ~1.3 times as compliant; without the correction (hold gain
    # 0) the SMC b = 25 missed eq. 7 by 1.8 deg RMS (issue 20's third round: 0.8)
    cfg = scenario_config(NOMINAL, [("body.youngs_modulus_pa", -0.2)])
    imp = (1.0, 25.0, 500.0)
    rms = {}
    for gain in (None, 0.0):
        params = {**SMC, "b": 25.0}
        if gain is not None:
            params["hold_gain_rad_per_pa"] = gain
        ctrl = ControllerDesign(NOMINAL, model=model).controller("smc", params)
        rms[gain] = true_metrics(*true_angle_run(cfg, ctrl), impedance=imp)["tracking_rms_deg"]
        if gain is None:
            assert 1.15 < ctrl.hold_ratio < 1.6
    assert rms[None] < 1.0 and rms[None] < 0.6 * rms[0.0], rms
