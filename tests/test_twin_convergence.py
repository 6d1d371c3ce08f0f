"""The twin's closed-loop answers survive a 5x smaller physics step (gas, valves and regulator
advance with the body at every step): overshoot and residual vibration within 0.5 deg."""

from __future__ import annotations

import pytest

from twin.experiments.jobs import compare_jobs, metrics_of, run_job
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
    job = next(j for j in compare_jobs(base, cfg, model, ZN_UNUSED) if j.label == label)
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
