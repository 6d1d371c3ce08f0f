"""Issue 10 on the converged twin: the default SMC designed ONCE on the nominal twin, run on
perturbed plants (metrics on the TRUE plate angle, not the sensor's), and figure 7's sweeps.

"Beats open loop" = overshoot lower, residual vibration at most half of open loop's, 2 %
settling sooner, each against the open loop on the same plant; no limit cycle = the true angle
stays within +-0.5 deg over the last second. Thresholds are the issue's.
"""

from __future__ import annotations

import itertools

import pytest

from twin.experiments import jobs
from twin.experiments.design import ControllerDesign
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
    js = jobs.sweep_jobs(NOMINAL, NOMINAL, "b", [10, 15, 20, 25, 30], model, base)
    js += jobs.sweep_jobs(NOMINAL, NOMINAL, "m", [0.5, 1, 2, 3, 4], model, base)
    js += jobs.sweep_jobs(NOMINAL, NOMINAL, "k", [250, 500, 750, 1000], model, base)
    return jobs.metrics_of(jobs.run_all(js))


def test_every_figure7_value_settles(sweeps):
    for name, mt in sweeps.items():
        assert mt["settling_time_s"] < 1.0, name  # of a 2 s record


def test_larger_b_less_overshoot(sweeps):
    os_ = [sweeps[f"smc_b{b}"]["overshoot_deg"] for b in (10, 15, 20, 25, 30)]
    assert all(a > b for a, b in itertools.pairwise(os_))


def test_larger_m_slower_settling_and_larger_amplitude(sweeps):
    ms = ("0.5", "1", "2", "3", "4")
    ts = [sweeps[f"smc_m{m}"]["settling_time_s"] for m in ms]
    swing = [sweeps[f"smc_m{m}"]["swing_deg"] for m in ms]
    assert all(a < b for a, b in itertools.pairwise(ts))
    assert all(a < b for a, b in itertools.pairwise(swing))


def test_larger_k_bar_larger_amplitude_from_250_to_500(sweeps):
    swing = [sweeps[f"smc_k{k}"]["swing_deg"] for k in (250, 500, 750, 1000)]
    assert swing[0] < swing[1]
    assert min(swing[2:]) > swing[0]  # the stiffer targets still swing more than k_bar = 250


@pytest.mark.xfail(
    strict=True,
    reason="robust default (gain_ratio 0.3): k_bar = 750 / 1000 swing 1.0 / 1.3 deg less than"
    " 500; the paper's a = 0.8 followed the faster target (41.2 deg at 750) but moved 0.97"
    " deg at a 5x finer step against 0.25 now (docs/control.md, figure 7)",
)
def test_larger_k_bar_larger_amplitude_above_500(sweeps):
    swing = [sweeps[f"smc_k{k}"]["swing_deg"] for k in (500, 750, 1000)]
    assert swing[0] < swing[1] < swing[2]
