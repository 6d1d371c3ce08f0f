"""Compare tracking-SMC parameter sets on the robustness study's draws (the tuning of issue 20).

    python scripts/smc_feedback_study.py --seed 100 --draws 50 --sensor bluetooth \
        [--ranges wide] [--perturb KEY=+-X%] [--physics-dt-s 0.0002] \
        [--design-perturb KEY=+-X%] \
        --variants '{"old": {"damping_gain_pa_per_rad_s": 3000, "surface_lambda_per_s": 16.7},
                     "new": {}}'

Open loop and the SMC b = 25 (m = 1, k_bar = 500) with each parameter set (keys of
``controllers.smc_tracking.TrackingParams``, {} = the defaults), designed once on the nominal
twin (the command model identified there, told the study's sensor as ``twin robustness`` does)
and run on the same draws (``twin.experiments.robustness.run_study``). Prints per set: draws
that beat open loop (``metrics.beats_open_loop``), limit-cycle flags, draws within 2 deg RMS of
eq. 7, the median tracking RMS, and one line per failing draw with its factors. The tuning
seeds are >= 100; the judged seeds 0-4 belong to ``twin robustness`` (docs/control.md).

``--design-perturb`` identifies the command model on a perturbed twin instead of the nominal
one (its hold is then the hold correction's reference; the draws stay around the nominal twin):
a model bank's member, as if an oracle chose it, for the draws near that corner
(docs/control.md, "Fourth round").
"""

from __future__ import annotations

import argparse
import json
import time

from twin.experiments import robustness as rb
from twin.experiments.identification import identify_command_model
from twin.experiments.metrics import beats_open_loop
from twin.experiments.perturb import parse_all, perturbed
from twin.physics.config import TwinConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--draws", type=int, default=50)
    ap.add_argument("--sensor", choices=rb.SENSORS, default="bluetooth")
    ap.add_argument("--ranges", choices=tuple(rb.RANGE_SETS), default="default")
    ap.add_argument("--perturb", action="append", default=[], help="centre of the draws")
    ap.add_argument("--physics-dt-s", type=float, default=None)
    ap.add_argument(
        "--design-perturb", action="append", default=[], help="the model's twin (repeatable)"
    )
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--variants", default='{"default": {}}', help="JSON: label -> params")
    a = ap.parse_args()
    nominal = TwinConfig()
    if a.physics_dt_s:
        nominal = nominal.with_overrides({"sim.physics_dt_s": a.physics_dt_s})
    model = identify_command_model(perturbed(nominal, parse_all(a.design_perturb)))
    smc = rb.tracking_smc_params(nominal, a.sensor)
    ctrls = {"open": ("open", {})}
    for label, extra in json.loads(a.variants).items():
        ctrls[label] = ("smc", {**smc, **extra})
    t0 = time.perf_counter()
    base = perturbed(nominal, parse_all(a.perturb))
    res = rb.run_study(
        nominal, base, ctrls, model, a.draws, a.seed, a.sensor, a.workers, None, a.ranges
    )
    rows, factors = res["rows"], {d["draw"]: d for d in res["draws"]}
    opened = {r["draw"]: r for r in rows if r["controller"] == "open"}
    for label in list(ctrls)[1:]:
        mine = [r for r in rows if r["controller"] == label]
        n_beat = n_lc = n_trk = 0
        for r in mine:
            o = opened[r["draw"]]
            beat = beats_open_loop(r, o)
            n_beat += all(beat.values())
            n_lc += bool(r["limit_cycle"])
            n_trk += r["tracking_rms_deg"] <= rb.TRACKING_OK_DEG
            if not all(beat.values()) or r["limit_cycle"]:
                f = " ".join(
                    f"{k}={v:.2f}" for k, v in factors[r["draw"]].items() if isinstance(v, float)
                )
                print(
                    f"  {label} draw {r['draw']}: misses {[k for k, v in beat.items() if not v]}"
                    f" settling {r['settling_s']:.2f} / open {o['settling_s']:.2f} s, limit"
                    f" cycle {r['limit_cycle']}, tracking {r['tracking_rms_deg']:.2f} deg | {f}"
                )
        trk = sorted(r["tracking_rms_deg"] for r in mine)
        print(
            f"{label}: beats open loop {n_beat}/{len(mine)}, limit cycles {n_lc}, within"
            f" {rb.TRACKING_OK_DEG:g} deg of eq. 7 {n_trk}/{len(mine)}, median tracking"
            f" {trk[len(trk) // 2]:.2f} deg"
        )
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
