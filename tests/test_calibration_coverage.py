"""Honest intervals on robots the twin cannot represent (issue 24, item 1).

Each log comes from a robot drawn by ``synthetic.mismatched_robot``: chambers whose areas, radii
and wall stiffnesses differ (normal 3 %, 2 %, 5 %), 5, 8 or 10 segments, shear or not, sensor
noise, drops and a bias. The default twin (5 rigid disks, no shear, symmetric chambers) is
fitted from the paper preset. The local J^T J std claims far more than it knows (the issue saw
error/std 20-55); the reported 95 % interval (the cluster-robust sandwich plus the consider
covariance of what the structure leaves out) must cover the generating value on at least 90 %
of the cases, and it must still say something: E within +-20 % (median half-width). The other
intervals are wide on this one-chamber experiment (docs/calibration.md: the plate mass trades
with E and the shear); that is what it can tell apart.
"""

from __future__ import annotations

import pytest

from twin.calibration import calibrate
from twin.calibration.synthetic import MISMATCH_TRUTH, mismatched_robot, write_cycle_log
from twin.physics.config import TwinConfig

SEEDS = range(1, 9)  # the docs' held-out set uses seeds 101.. (scripts/calibration_coverage.py)


@pytest.mark.slow
def test_intervals_cover_the_generating_values_of_mismatched_robots(tmp_path):
    covered, local_covered, total, widths = 0, 0, 0, []
    start = TwinConfig()
    for seed in SEEDS:
        cfg, _ = mismatched_robot(seed)
        log = write_cycle_log(cfg, 4, tmp_path / f"robot{seed}.csv")
        res = calibrate(log, start, list(MISMATCH_TRUTH), n_starts=1)
        for key, p in res.parameters().items():
            true = MISMATCH_TRUTH[key]
            lo, hi = p["interval_95"]
            covered += lo <= true <= hi
            if p["std"] is not None:
                local_covered += abs(p["value"] - true) <= 1.96 * p["std"]
            total += 1
            if key == "body.youngs_modulus_pa":
                widths.append((hi - lo) / 2 / true)
    assert covered >= 0.9 * total, (covered, total)
    assert local_covered <= 0.6 * total  # the J^T J std alone does not cover: the test bites
    assert sorted(widths)[len(widths) // 2] < 0.2, widths  # E's median relative half-width
