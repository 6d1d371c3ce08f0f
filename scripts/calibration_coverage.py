"""Coverage of the calibration's 95 % intervals on robots the twin cannot represent.

    PYTHONPATH=. python scripts/calibration_coverage.py [--seeds 101-112] [--cycles 4]

Each robot is ``twin.calibration.synthetic.mismatched_robot(seed)`` (the tests use seeds 1-8;
the default here, 101-112, is a held-out set no test contains). Prints one row per parameter
and robot (error, error / local std, error / robust std, the interval, covered) and the
coverage of the local J^T J std (1.96 std), of the robust std alone and of the reported
interval. docs/calibration.md quotes its output.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from twin.calibration import calibrate
from twin.calibration.synthetic import MISMATCH_TRUTH, mismatched_robot, write_cycle_log
from twin.physics.config import TwinConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="101-112", help="first-last robot seeds")
    ap.add_argument("--cycles", type=int, default=4, help="paper cycles per log")
    a = ap.parse_args()
    first, last = (int(x) for x in a.seeds.split("-"))
    n = {"local": 0, "robust": 0, "interval": 0, "all": 0}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(first, last + 1):
            cfg, draws = mismatched_robot(seed)
            log = write_cycle_log(cfg, a.cycles, Path(tmp) / f"robot{seed}.csv")
            t0 = time.perf_counter()
            res = calibrate(log, TwinConfig(), list(MISMATCH_TRUTH), n_starts=1)
            print(f"robot {seed}: {draws['body.n_segments']} segments, shear"
                  f" {draws['body.shear']}, areas {draws['body.chamber_area_deviation']};"
                  f" {res.counters['twin_runs']} twin runs, {time.perf_counter() - t0:.1f} s,"
                  f" validation {res.fit_free_run_val_pct:.1f} %")  # fmt: skip
            for key, p in res.parameters().items():
                true = MISMATCH_TRUTH[key]
                err = p["value"] - true
                lo, hi = p["interval_95"]
                loc = p["std"] is not None and abs(err) <= 1.96 * p["std"]
                rob = p["std_robust"] is not None and abs(err) <= 1.96 * p["std_robust"]
                cov = lo <= true <= hi
                n["local"] += loc
                n["robust"] += rob
                n["interval"] += cov
                n["all"] += 1
                e_std = err / p["std"] if p["std"] else float("nan")
                e_rob = err / p["std_robust"] if p["std_robust"] else float("nan")
                print(f"  {key:<24} error {100 * err / true:+7.2f} %  error/std {e_std:+7.1f}"
                      f"  error/robust {e_rob:+7.1f}  interval {lo:.4g}..{hi:.4g}"
                      f"  covers {cov}")  # fmt: skip
    t = n["all"]
    print(
        f"coverage over {t}: local 1.96 std {n['local'] / t:.0%}, robust 1.96 std"
        f" {n['robust'] / t:.0%}, reported 95 % interval {n['interval'] / t:.0%}"
    )


if __name__ == "__main__":
    main()
