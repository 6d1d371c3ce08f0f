"""Closed-loop checks on the default twin (figures 7 and 8 of Khan and Li 2024).

One module-scoped set of runs (designed and run as ``twin compare`` does) feeds every check.
Thresholds are the issue's.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from controllers.impedance import ImpedanceSpec
from twin.experiments import jobs as compare
from twin.physics.config import TwinConfig

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def cfg() -> TwinConfig:
    return TwinConfig()


@pytest.fixture(scope="module")
def fig8(cfg):
    model, zn = compare.design(cfg, True, True)
    runs = compare.run_all(compare.compare_jobs(cfg, model, zn))
    return runs, compare.metrics_of(runs), model


@pytest.fixture(scope="module")
def sweeps(cfg, fig8):
    model = fig8[2]  # designed once, on the nominal twin
    base = {"m": 1.0, "b": 20.0, "k_bar": 500.0}
    jobs = compare.sweep_jobs(cfg, "b", [15.0, 20.0, 25.0, 30.0], model, base)
    jobs += compare.sweep_jobs(cfg, "m", [1.0, 2.0, 4.0], model, base)
    runs = compare.run_all(jobs)
    return compare.metrics_of(runs)


def _impedance_rms_deg(run, b: float) -> float:
    k0 = run.release_index
    n = round(1.0 / run.dt)
    free = (
        ImpedanceSpec(m=1.0, b=b, k_bar=500.0)
        .discretize(run.dt)
        .free_response(float(run.signed_angle_rad[k0]), n)
    )
    return float(np.sqrt(np.mean((run.signed_angle_rad[k0 : k0 + n + 1] - free) ** 2)) / DEG)


def test_open_loop_keeps_the_paper_swing_and_settling(fig8):
    mt = fig8[1]["open"]
    assert 45.0 <= mt["swing_deg"] <= 55.0
    assert 0.68 <= mt["settling_time_s"] <= 0.92


def test_every_run_is_finite(fig8):
    # (sealed chambers leave [0, supply] when the body changes their volume: no bound here;
    # the polytropic law is tested in test_twin_pneumatics.py)
    runs = fig8[0]
    for name, r in runs.items():
        assert np.all(np.isfinite(r.signed_angle_rad)) and np.all(np.isfinite(r.pressure_pa)), name


@pytest.mark.parametrize("b", [20.0, 25.0])
def test_smc_follows_the_impedance_model(fig8, b):
    # issue 20's 1.0 deg over the first second (issue 10 asked for 1.5; the robust SMC met
    # neither: 1.83 / 1.81); measured 0.54 / 0.53 with the tracking default
    assert _impedance_rms_deg(fig8[0][f"smc_b{b:g}"], b) <= 1.0


@pytest.mark.parametrize("b", [20.0, 25.0])
def test_smc_tracks_the_impedance_model_better_than_one_sample_late(fig8, b):
    # a command only sets the next sample's pressure: the loop must do better than the target
    # shifted by that one sample
    run = fig8[0][f"smc_b{b:g}"]
    k0, n = run.release_index, round(1.0 / run.dt)
    free = (
        ImpedanceSpec(m=1.0, b=b, k_bar=500.0)
        .discretize(run.dt)
        .free_response(float(run.signed_angle_rad[k0]), n)
    )
    late = np.r_[free[0], free[:-1]]
    assert _impedance_rms_deg(run, b) < float(np.sqrt(np.mean((late - free) ** 2))) / DEG


def test_overshoot_is_ordered_b25_below_b20_below_open_loop(fig8):
    mt = fig8[1]
    assert mt["smc_b25"]["overshoot_deg"] < mt["smc_b20"]["overshoot_deg"]
    assert mt["smc_b20"]["overshoot_deg"] < mt["open"]["overshoot_deg"]


def test_smc_b25_removes_most_of_the_residual_vibration(fig8):
    mt = fig8[1]
    assert mt["smc_b25"]["residual_vibration_deg"] <= 0.2 * mt["open"]["residual_vibration_deg"]


@pytest.mark.parametrize("name", ["pid_k1_1_k2_1.5", "pid_k1_1.5_k2_0.5"])
def test_paper_pid_overshoot_is_comparable_to_smc_b20(fig8, name):
    mt = fig8[1]
    assert 2.0 <= mt[name]["overshoot_deg"] <= 6.0  # paper: about 4 deg
    # the PID gain was chosen to put its overshoot near SMC b = 20's (figure 8d); the robust
    # default now overshoots 2.3 deg at b = 20 (2.8 with gain ratio 0.8, 3.8 before the
    # reference model), the PIDs 4.9: within 3 deg
    assert abs(mt[name]["overshoot_deg"] - mt["smc_b20"]["overshoot_deg"]) <= 3.0


def test_increasing_b_lowers_the_overshoot(sweeps):
    os_ = [sweeps[f"smc_b{b:g}"]["overshoot_deg"] for b in (15, 20, 25, 30)]
    assert all(a > b for a, b in itertools.pairwise(os_))


def test_increasing_m_lengthens_settling(sweeps):
    ts = [sweeps[f"smc_m{m:g}"]["settling_time_s"] for m in (1, 2, 4)]
    ts_1deg = [sweeps[f"smc_m{m:g}"]["settling_time_1deg_s"] for m in (1, 2, 4)]
    # every m settles inside the 2 s record, later for a heavier target (m = 4's own target
    # settles after 1.02 s); the coarser 1 deg band separates m = 1 from the heavier ones
    assert ts[0] < ts[1] <= ts[2] < 1.5
    assert ts_1deg[0] < min(ts_1deg[1], ts_1deg[2])


def test_increasing_m_raises_overshoot_and_iae(sweeps):
    mts = [sweeps[f"smc_m{m:g}"] for m in (1, 2, 4)]
    assert mts[0]["overshoot_deg"] < mts[1]["overshoot_deg"] < mts[2]["overshoot_deg"]
    assert mts[0]["iae_deg_s"] < mts[1]["iae_deg_s"] < mts[2]["iae_deg_s"]


def test_smc_with_a_low_gain_ratio_stays_robust_on_a_softer_robot(cfg):
    """Wear (E -20 %), controllers designed on the nominal twin: with G/delta = 0.3 the SMC still
    beats open loop clearly (the default 0.8 tracks the nominal model closer but chatters here;
    see the smc module docstring)."""
    soft = compare.perturbed(cfg, [compare.parse_perturbation("youngs_modulus=-20%")])
    model, _ = compare.design(cfg, True, False, variant="robust")
    jobs = [
        j
        for j in compare.compare_jobs(soft, model, dict.fromkeys(
            ("k1", "k2", "gain_pa_per_rad_s", "ku_pa_per_rad", "tu_s"), 1.0),
            smc_extra={"gain_ratio": 0.3, "variant": "robust"})
        if j.label in ("open", "smc_b25")
    ]  # fmt: skip
    mt = compare.metrics_of(compare.run_all(jobs))
    assert mt["smc_b25"]["overshoot_deg"] < 0.5 * mt["open"]["overshoot_deg"]
    assert mt["smc_b25"]["residual_vibration_deg"] < 0.5 * mt["open"]["residual_vibration_deg"]
