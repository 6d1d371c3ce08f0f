"""The twin's closed-loop answers survive a 5x smaller physics step (gas, valves and regulator
advance with the body at every step): overshoot and residual vibration within 0.5 deg.

Two cases. (1) Every controller designed once on the default (1 ms) twin, run at 1 ms and at
0.2 ms: the plant alone changes. (2) What ``twin compare --physics-dt-s`` does: the SMC's ARX
model identified on the twin it then runs on, so the model changes too (its one-period input
gain B_0 is 2.6 % lower on the 0.2 ms twin: the regulator's hold band, docs/control.md), nominal
and with E -20 %, b = 20 and 25.
"""

from __future__ import annotations

import pytest

from twin.experiments.jobs import compare_jobs, metrics_of, run_job
from twin.experiments.perturb import parse_all, perturbed
from twin.physics.config import TwinConfig

pytestmark = pytest.mark.slow
TOL_DEG = 0.5
# the controllers are designed once on the default twin; ZN gains are not needed by these runs
ZN_UNUSED = {"k1": 1.0, "k2": 1.0, "gain_pa_per_rad_s": 1.0}


@pytest.fixture(scope="module")
def model():
    from twin.experiments.identification import identify_default_model

    return identify_default_model(TwinConfig())


def _metrics(label: str, model, dt: float) -> dict:
    base = TwinConfig()
    cfg = base.with_overrides({"sim.physics_dt_s": dt})
    job = next(j for j in compare_jobs(cfg, model, ZN_UNUSED) if j.label == label)
    return metrics_of({label: run_job(job)})[label]


@pytest.mark.parametrize(
    "label",
    [
        "open",
        "pid_k1_1_k2_1.5",
        "smc_b25",
    ],
)
def test_closed_loop_metrics_survive_a_5x_finer_physics_step(label, model):
    coarse, fine = _metrics(label, model, 1e-3), _metrics(label, model, 2e-4)
    for key in ("overshoot_deg", "residual_vibration_deg"):
        assert abs(coarse[key] - fine[key]) <= TOL_DEG, (key, coarse[key], fine[key])
    assert fine["swing_deg"] > 30.0  # a real release, not a run that did nothing


def _designed_on(dt: float, perturb: list[str], label: str) -> dict:
    from twin.experiments.identification import identify_default_model

    nominal = TwinConfig().with_overrides({"sim.physics_dt_s": dt})
    plant = perturbed(nominal, parse_all(perturb))
    model = identify_default_model(nominal)
    job = next(j for j in compare_jobs(plant, model, ZN_UNUSED) if j.label == label)
    return metrics_of({label: run_job(job)})[label]


@pytest.mark.parametrize("perturb", [[], ["youngs_modulus=-20%"]], ids=["nominal", "E-20%"])
@pytest.mark.parametrize("label", ["smc_b20", "smc_b25"])
def test_smc_designed_on_each_twin_survives_a_5x_finer_physics_step(label, perturb):
    coarse, fine = _designed_on(1e-3, perturb, label), _designed_on(2e-4, perturb, label)
    for key in ("overshoot_deg", "residual_vibration_deg"):
        assert abs(coarse[key] - fine[key]) <= TOL_DEG, (key, coarse[key], fine[key])
    assert fine["swing_deg"] > 30.0
