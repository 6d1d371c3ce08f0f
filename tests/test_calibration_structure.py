"""The structure check (issue 24, item 2): residual whiteness and independence of the input,
one line naming what to try when they fail, and ``--structure`` ranking candidate structures by
held-out fit. Oracles: processes whose correlation is known (white noise, an AR(1) residual, a
residual that follows the input), and a robot that shears, which the default twin does not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.calibration import calibrate
from twin.calibration.engine import rank_structures
from twin.calibration.structure import residual_whiteness, structure_advice
from twin.calibration.synthetic import write_cycle_log
from twin.physics.config import TwinConfig


def test_whiteness_and_independence_on_known_processes():
    rng = np.random.default_rng(5)
    n = 700
    u = np.repeat(rng.choice([0.0, 1.0], n // 35), 35)
    e = rng.standard_normal(n)
    white = residual_whiteness(e, u)
    assert white["white"] and white["independent"] and structure_advice(white) is None
    ar = np.zeros(n)
    for k in range(1, n):  # AR(1), a = 0.6: rho(1) = 0.6
        ar[k] = 0.6 * ar[k - 1] + e[k]
    c = residual_whiteness(ar, u)
    assert not c["white"] and c["autocorr_max"] == pytest.approx(0.6, abs=0.08)
    follows = residual_whiteness(e + 1.5 * (u - u.mean()), u)  # the input leaks into it
    assert not follows["independent"]
    line = structure_advice(follows)
    assert line is not None and "\n" not in line and "--structure" in line and "shear" in line


@pytest.mark.slow
def test_a_shearing_robot_fails_the_check_and_shear_ranks_first(tmp_path):
    robot = TwinConfig().with_overrides(
        {"body.shear": True, "body.youngs_modulus_pa": 80e3,
         "sensor.noise_std_rad": math.radians(0.2), "sensor.seed": 2}
    )  # fmt: skip
    log = write_cycle_log(robot, 4, tmp_path / "shear.csv")
    keys = ["body.youngs_modulus_pa", "body.damping_beta_s", "body.plate_mass_kg"]
    res = calibrate(log, TwinConfig(), keys, n_starts=1, consider=False)
    assert not res.structure_check["white"] and res.structure_check["advice"]
    ranking = rank_structures(log, TwinConfig(), keys, res)
    assert ranking[0]["candidate"] == "body.shear = True", ranking
    assert ranking[0]["fit_free_run_val_pct"] > res.fit_free_run_val_pct + 0.5
    assert {r["candidate"].split(" ")[0] for r in ranking} >= {
        "as", "body.n_segments", "body.shear", "chamber"
    }  # fmt: skip
