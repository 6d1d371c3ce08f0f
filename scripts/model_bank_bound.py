"""The ceiling of a model bank for the tracking SMC: each draw's design on its own body parameters.

    python scripts/model_bank_bound.py --seed 3 --sensor bluetooth --ranges wide \
        [--keys youngs_modulus,plate_mass] [--draws 50] [--physics-dt-s 0.0002] [--perturb ...]

For every draw of ``twin robustness`` (``twin.experiments.robustness.draw_config``) the SMC
b = 25 (m = 1, k_bar = 500) runs twice: designed as ``twin robustness`` does (the command model
identified on the nominal twin, the hold correction on top) and designed on the nominal twin
with the draw's OWN factors of ``--keys`` (the model an oracle would pick from a bank over
those parameters, its hold the correction's reference). The second is the best any scheme that
identifies those parameters before the release (a bank, a gain schedule, a pre-release
identification) can do with this feedforward and feedback. Prints per design the draws within
2 deg RMS of eq. 7, the draws that beat open loop, and one line per draw outside 2 deg.
Issue 20, docs/control.md "Fourth round".
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

from twin.experiments import robustness as rb
from twin.experiments.design import ControllerDesign
from twin.experiments.identification import identify_command_model
from twin.experiments.metrics import beats_open_loop
from twin.experiments.perturb import parse_all, perturbed
from twin.physics.config import TwinConfig

IMPEDANCE = (1.0, 25.0, 500.0)  # m [kg m^2 units of eq. 7], b, k_bar: the study's SMC b = 25


def one_draw(args: tuple) -> dict:
    """Open loop, the nominal design and the oracle design on draw ``index``: {"draw",
    "factors", "open", "nominal", "oracle"} (the SMC rows with the hold ratio kappa [-])."""
    nominal, base, seed, index, sensor, ranges, keys, nominal_model = args
    table = rb.ranges_named(ranges)
    cfg, f = rb.draw_config(base, seed, index, sensor, table)
    own = {}
    for name in keys:
        for key in table[name][0]:
            section, field = key.split(".")
            own[key] = getattr(getattr(nominal, section), field) * f[name]
    oracle_model = identify_command_model(nominal.with_overrides(own))
    smc = rb.tracking_smc_params(nominal, sensor, *IMPEDANCE)
    out = {"draw": index, "factors": f}
    run, true = rb.true_angle_run(cfg, ControllerDesign(nominal).controller("open", {}))
    out["open"] = rb.true_metrics(run, true)
    for label, model in (("nominal", nominal_model), ("oracle", oracle_model)):
        ctrl = ControllerDesign(nominal, model=model).controller("smc", smc)
        run, true = rb.true_angle_run(cfg, ctrl)
        out[label] = {**rb.true_metrics(run, true, IMPEDANCE), "hold_ratio": ctrl.hold_ratio}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--draws", type=int, default=50)
    ap.add_argument("--sensor", choices=rb.SENSORS, default="bluetooth")
    ap.add_argument("--ranges", choices=tuple(rb.RANGE_SETS), default="wide")
    ap.add_argument("--keys", default="youngs_modulus,plate_mass", help="the bank's parameters")
    ap.add_argument("--perturb", action="append", default=[], help="centre of the draws")
    ap.add_argument("--physics-dt-s", type=float, default=None)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    keys = [k for k in a.keys.split(",") if k]
    table = rb.ranges_named(a.ranges)
    for k in keys:
        if k not in table:
            ap.error(f"--keys {k!r}; allowed: {', '.join(table)}")
    nominal = TwinConfig()
    if a.physics_dt_s:
        nominal = nominal.with_overrides({"sim.physics_dt_s": a.physics_dt_s})
    base = perturbed(nominal, parse_all(a.perturb))
    model = identify_command_model(nominal)
    t0 = time.perf_counter()
    jobs = [(nominal, base, a.seed, i, a.sensor, a.ranges, keys, model) for i in range(a.draws)]
    with ProcessPoolExecutor(max_workers=a.workers) as pool:
        results = list(pool.map(one_draw, jobs))
    for r in results:
        worst = max(r["nominal"]["tracking_rms_deg"], r["oracle"]["tracking_rms_deg"])
        if worst > rb.TRACKING_OK_DEG:
            f = " ".join(f"{k}={v:.2f}" for k, v in r["factors"].items() if isinstance(v, float))
            print(
                f"  draw {r['draw']}: nominal {r['nominal']['tracking_rms_deg']:.2f}, oracle"
                f" {r['oracle']['tracking_rms_deg']:.2f} deg | {f}"
            )
    for label in ("nominal", "oracle"):
        within = sum(r[label]["tracking_rms_deg"] <= rb.TRACKING_OK_DEG for r in results)
        beat = sum(all(beats_open_loop(r[label], r["open"]).values()) for r in results)
        lc = sum(bool(r[label]["limit_cycle"]) for r in results)
        print(
            f"{label}: within {rb.TRACKING_OK_DEG:g} deg of eq. 7 {within}/{len(results)},"
            f" beats open loop {beat}/{len(results)}, limit cycles {lc}"
        )
    print(f"({time.perf_counter() - t0:.0f} s, keys {','.join(keys)})")


if __name__ == "__main__":
    main()
