"""The robustness scenario table of issue 10: SMC b = 20 / 25, ZN PID and open loop, designed
once on the nominal twin and run on perturbed twins.

Every controller is designed on the NOMINAL twin (the SMC's ARX model identified there, the ZN
gains found there, the command limit from its supply); each scenario changes only the plant it
runs on. Metrics are computed on the TRUE plate angle (the twin's, not the noisy sensor's):
overshoot, residual vibration, 2 % settling time, the largest |angle| and the valve switches per
second in the last second of the run, and for the SMC the RMS distance to the eq. 7 free response
over the first second. A controller "beats open loop" when its overshoot is lower, its residual
vibration at most half of open loop's and it settles sooner, each by the margin of
``twin.experiments.metrics.BEAT_MARGINS`` (20 % lower overshoot and settling).

    .venv/bin/python scripts/scenarios.py                      # the defaults (1 ms physics step)
    .venv/bin/python scripts/scenarios.py --physics-dt-s 0.0002  # 5x finer
    .venv/bin/python scripts/scenarios.py --smc variant=paper --only nominal bluetooth
    .venv/bin/python scripts/scenarios.py --model runs/identify-.../arx_model.json

Prints a markdown table on stdout (progress on stderr); ``--json FILE`` also writes the numbers.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

DEG = math.pi / 180.0

from twin.experiments.robustness import (  # noqa: E402
    SCENARIOS,
    scenario_config,
    true_angle_run,
)


@dataclasses.dataclass(frozen=True)
class Job:
    scenario: str
    label: str
    kind: str
    params: dict[str, Any]
    cfg: Any  # plant TwinConfig
    model: Any = None


def run_job(job: Job) -> dict[str, Any]:
    from controllers.registry import build_controller
    from twin.experiments.design import hold_gain
    from twin.experiments.episode import impedance_reference
    from twin.experiments.metrics import deactuation_metrics

    cfg = job.cfg
    params = dict(job.params)
    if params.get("variant") == "tracking":  # the design knows the sensor it will read
        params.setdefault("sensor_latency_s", cfg.sensor.latency_s)
        params.setdefault("sensor_noise_std_rad", cfg.sensor.noise_std_rad)
        params.setdefault("hold_gain_rad_per_pa", hold_gain(job.model))  # as the design does
    ctrl = build_controller(job.kind, dt=cfg.sim.control_period_s, model=job.model, **params)
    run, true = true_angle_run(cfg, ctrl)
    k0, dt = run.release_index, run.dt
    mt = deactuation_metrics(run.t_s, true, k0)
    n_last = round(1.0 / dt)
    last = true[-n_last:]
    valves = run.valve_state[-n_last - 1 :]
    switches = int(np.count_nonzero(np.diff(valves.astype(int), axis=0)))
    out = {
        "scenario": job.scenario,
        "controller": job.label,
        "overshoot_deg": mt["overshoot_deg"],
        "residual_deg": mt["residual_vibration_deg"],
        "settling_s": math.inf if mt["settling_time_s"] is None else mt["settling_time_s"],
        "last_s_max_abs_deg": float(np.max(np.abs(last)) / DEG),
        "switches_per_s_last_s": switches / (n_last * dt),
        "tracking_rms_deg": math.nan,
    }
    if job.kind == "smc":
        r = dataclasses.replace(run, signed_angle_rad=true)
        ref = impedance_reference(r, job.params["m"], job.params["b"], job.params["k_bar"])
        n1 = round(1.0 / dt)
        err = (true - ref)[k0 : k0 + n1 + 1]
        out["tracking_rms_deg"] = float(np.sqrt(np.mean(err**2)) / DEG)
    return out


def beats(row: dict[str, Any], open_row: dict[str, Any]) -> bool:
    from twin.experiments.metrics import beats_open_loop

    return all(beats_open_loop(row, open_row).values())


def no_limit_cycle(row: dict[str, Any]) -> bool:
    return row["last_s_max_abs_deg"] <= 0.5


def markdown(rows: list[dict[str, Any]]) -> str:
    opens = {r["scenario"]: r for r in rows if r["controller"] == "open"}
    head = (
        "| scenario | controller | overshoot [deg] | residual [deg] | settling 2% [s] |"
        " last 1 s max abs [deg] | switches/s last 1 s | tracking RMS [deg] | beats open |"
    )
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        o = opens.get(r["scenario"])
        verdict = (
            "-" if r["controller"] == "open" or o is None else ("yes" if beats(r, o) else "NO")
        )
        trk = "" if math.isnan(r["tracking_rms_deg"]) else f"{r['tracking_rms_deg']:.2f}"
        lines.append(
            f"| {r['scenario']} | {r['controller']} | {r['overshoot_deg']:.2f} |"
            f" {r['residual_deg']:.2f} | {r['settling_s']:.2f} | {r['last_s_max_abs_deg']:.2f} |"
            f" {r['switches_per_s_last_s']:.0f} | {trk} | {verdict} |"
        )
    return "\n".join(lines)


def _value(text: str) -> Any:
    from twin.cli.config import parse_value

    return None if text.lower() == "none" else parse_value(text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--physics-dt-s", type=float, default=0.001, help="[s] (default 0.001)")
    ap.add_argument("--duration-s", type=float, default=2.0, help="run after release [s]")
    ap.add_argument(
        "--smc",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="SMC parameter for both SMC runs (repeatable), e.g. variant=paper or variant=robust"
        " (default: the tracking SMC)",
    )
    ap.add_argument("--model", metavar="ARX.json", help="SMC model (default: identified)")
    ap.add_argument("--only", nargs="+", metavar="SCENARIO", help="subset of the scenarios")
    ap.add_argument("--controllers", nargs="+", default=["open", "smc_b20", "smc_b25", "pid_zn"])
    ap.add_argument(
        "--zn-design",
        default="nominal",
        metavar="SCENARIO",
        help="twin the ZN experiment runs on (default: nominal)",
    )
    ap.add_argument(
        "--pid-epsilon",
        type=float,
        default=0.0,
        metavar="RAD_S",
        help="deadband of the ZN PID on |sigma| [rad/s] (eq. 17's epsilon)",
    )
    ap.add_argument("--zn-rule", default="some-overshoot", help="ZN rule (controllers.ZN_RULES)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    args = ap.parse_args(argv)

    from controllers.arx_model import ArxModel
    from controllers.base import ControllerError
    from twin.experiments.design import DEFAULT_SMC_VARIANT
    from twin.experiments.identification import identify_command_model, identify_default_model
    from twin.physics.config import TwinConfig

    t0 = time.perf_counter()
    nominal = TwinConfig().with_overrides(
        {
            "sim.physics_dt_s": args.physics_dt_s,
            "experiment.duration_s": args.duration_s,
        }
    )
    names = args.only or list(SCENARIOS)
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        print(f"--only {unknown}; allowed: {list(SCENARIOS)}", file=sys.stderr)
        return 2
    smc_extra = {}
    for item in args.smc:
        key, _, text = item.partition("=")
        smc_extra[key.strip()] = _value(text.strip())
    p_max = nominal.pneumatics.supply_pressure_pa
    ctrl: dict[str, tuple[str, dict[str, Any]]] = {"open": ("open", {})}
    model = None
    if any(c.startswith("smc") for c in args.controllers):
        print("identifying the SMC model on the nominal twin", file=sys.stderr)
        smc_extra.setdefault("variant", DEFAULT_SMC_VARIANT)
        identify = (
            identify_command_model if smc_extra["variant"] == "tracking" else identify_default_model
        )
        model = ArxModel.load(args.model) if args.model else identify(nominal)
        for b in (20.0, 25.0):
            ctrl[f"smc_b{b:g}"] = (
                "smc",
                {"m": 1.0, "b": b, "k_bar": 500.0, "p_max_pa": p_max, **smc_extra},
            )
    if "pid_zn" in args.controllers:
        print("Ziegler-Nichols on the nominal twin", file=sys.stderr)
        try:
            from controllers.ziegler_nichols import zn_gains
            from twin.experiments.tuning import ultimate_gain_on_twin

            ult = ultimate_gain_on_twin(scenario_config(nominal, SCENARIOS[args.zn_design]))
            print(f"ZN: ku = {ult.ku:.4g} Pa/rad, tu = {ult.tu_s:.4g} s", file=sys.stderr)
            zn = zn_gains(ult.ku, ult.tu_s, args.zn_rule)
            gain, k1, k2 = zn.sigma_form()
            ctrl["pid_zn"] = (
                "pid",
                {
                    "k1": k1,
                    "k2": k2,
                    "gain_pa_per_rad_s": gain,
                    "p_max_pa": p_max,
                    "epsilon_rad_s": args.pid_epsilon,
                },
            )
        except ControllerError as exc:
            print(f"ZN refused: {exc}", file=sys.stderr)
    jobs = [
        Job(s, label, *ctrl[label], scenario_config(nominal, SCENARIOS[s]), model)
        for s in names
        for label in args.controllers
        if label in ctrl
    ]
    print(f"running {len(jobs)} deactuations", file=sys.stderr)
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            rows = list(pool.map(run_job, jobs))
    else:
        rows = [run_job(j) for j in jobs]
    print(markdown(rows))
    opens = {r["scenario"]: r for r in rows if r["controller"] == "open"}
    for label in args.controllers:
        if label == "open":
            continue
        mine = [r for r in rows if r["controller"] == label and r["scenario"] in opens]
        n_beat = sum(beats(r, opens[r["scenario"]]) for r in mine)
        n_quiet = sum(no_limit_cycle(r) for r in mine)
        print(
            f"{label}: beats open loop on {n_beat}/{len(mine)}, last second within 0.5 deg"
            f" on {n_quiet}/{len(mine)}"
        )
    print(
        f"({time.perf_counter() - t0:.0f} s; physics step {args.physics_dt_s} s,"
        f" SMC extra {smc_extra})",
        file=sys.stderr,
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"smc_extra": smc_extra, "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
