"""``twin robustness``: the Monte Carlo study of ``twin.experiments.robustness`` from the shell.

Designs every controller ONCE on the nominal twin (the SMC's ARX model identified there, the ZN
gains found there), runs them on ``--draws`` plant draws on ``--workers`` processes, prints the
table and writes robustness.csv, robustness.json, robustness.png and robustness.rrd.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path
from typing import Any

from twin.cli.args import add_config_arguments, add_output_arguments, bounded_int, workers
from twin.cli.cluster_args import add_cluster_arguments, batched_from_args, cluster_from_args
from twin.cli.config import config_from_args
from twin.cli.control_args import (
    add_perturb_argument,
    add_pid_tuned_argument,
    add_smc_argument,
    perturbations,
    pid_tuned,
    smc_variant,
)
from twin.cli.output import print_json, progress, progress_bar
from twin.cli.runfolder import new_run_dir
from twin.experiments import robustness as rb
from twin.experiments.cluster import check_cluster
from twin.experiments.jobs import design
from twin.experiments.perturb import describe_all, perturbed
from twin.experiments.runlog import write_json


def format_table(summary: dict[str, dict[str, Any]], draws: int) -> str:
    """Per controller: share of draws beating open loop per metric, median / worst metrics."""
    head = (
        f"{'controller':10s}  {'beats open (os/res/settle/all)':>31s}  {'overshoot [deg]':>15s}"
        f"  {'residual [deg]':>15s}  {'settling [s]':>13s}  {'last 1 s |max| [deg]':>20s}"
        f"  {'limit cycles':>12s}  {'eq. 7 RMS [deg]':>15s}"
    )
    lines = [f"{draws} draws; median / worst of each metric", head, "-" * len(head)]
    for label, s in summary.items():
        trk = (
            f"{s['median_tracking_rms_deg']:5.2f} / {s['worst_tracking_rms_deg']:5.2f}"
            if "median_tracking_rms_deg" in s
            else "-"
        )
        if label == "open":
            beat = "-"
        else:
            beat = (
                "/".join(
                    f"{round(s[k] * draws)}"
                    for k in ("beats_overshoot_deg", "beats_residual_deg", "beats_settling_s")
                )
                + f"/{round(s['beats_all'] * draws)} of {draws}"
            )
        lines.append(
            f"{label:10s}  {beat:>31s}"
            f"  {s['median_overshoot_deg']:6.2f} / {s['worst_overshoot_deg']:6.2f}"
            f"  {s['median_residual_deg']:6.2f} / {s['worst_residual_deg']:6.2f}"
            f"  {s['median_settling_s']:5.2f} / {s['worst_settling_s']:5.2f}"
            f"  {s['median_last_s_max_abs_deg']:9.2f} / {s['worst_last_s_max_abs_deg']:5.2f}"
            f"  {s['limit_cycles']:12d}  {trk:>15s}"
        )
    return "\n".join(lines)


# more draws than this take hours on a workstation; the study's shares settle long before
MAX_DRAWS = 100_000


def write_csv(path: Path, rows: list[dict[str, Any]], draws: list[dict[str, Any]]) -> Path:
    """One line per (draw, controller): the draw's factors and the controller's metrics."""
    factors = {d["draw"]: d for d in draws}
    table = [{**factors[r["draw"]], **r} for r in rows]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(table[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(table)
    return path


def cmd_robustness(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    nominal = config_from_args(args)
    check_cluster(cluster_from_args(args))  # before the design: a bad address fails at once
    perturbs = perturbations(args)
    base = perturbed(nominal, perturbs)  # the centre of the plant draws
    tuned = pid_tuned(args)  # a bad file fails before the design work
    quiet = args.json
    say = (lambda s: None) if quiet else progress
    if args.model:
        from controllers.arx_model import ArxModel

        model = ArxModel.load(args.model)
        _, zn = design(nominal, False, not args.no_pid, say, args.workers)
    else:
        model, zn = design(nominal, True, not args.no_pid, say, args.workers, args.smc)
    t_design = time.perf_counter() - t0
    smc = smc_variant(args)
    if smc["variant"] == "tracking":
        smc.update(rb.sensor_knowledge(nominal, args.sensor))
    ctrls = rb.study_controllers(nominal.pneumatics.supply_pressure_pa, zn, smc, tuned)
    where = cluster_from_args(args) or f"{args.workers} workers"
    say(f"running {args.draws} draws x {len(ctrls)} controllers on {where}")
    bar = progress_bar(range(args.draws), total=args.draws, desc="draws", args=args)
    tick = iter(bar)

    def on_done() -> None:
        next(tick, None)

    t1 = time.perf_counter()
    res = rb.run_study(
        nominal,
        base,
        ctrls,
        model,
        args.draws,
        args.seed,
        args.sensor,
        args.workers,
        on_done,
        args.ranges,
        cluster_from_args(args),
        batched_from_args(args),
    )
    for _ in tick:  # close the bar
        pass
    t_draws = time.perf_counter() - t1
    folder = new_run_dir("robustness", args.out)
    info = {
        "command": "robustness",
        "draws": args.draws,
        "seed": args.seed,
        "sensor": args.sensor,
        "smc": args.smc,
        "perturb": describe_all(perturbs),
        "range_set": args.ranges,
        "ranges": {
            k: {"keys": list(v[0]), "lo": v[1], "hi": v[2]}
            for k, v in rb.ranges_named(args.ranges).items()
        },
        "controllers": {k: {"kind": v[0], "params": v[1]} for k, v in ctrls.items()},
        "summary": res["summary"],
        "rows": res["rows"],
        "draw_factors": res["draws"],
        "run_folder": str(folder),
    }
    write_json(folder / "robustness.json", info)
    write_csv(folder / "robustness.csv", res["rows"], res["draws"])
    (folder / "config.toml").write_text(nominal.to_toml())
    from twin.figures.robustness import write_robustness_figure

    title = (
        f"robustness: {args.draws} draws, seed {args.seed}, sensor {args.sensor},"
        f" ranges {args.ranges}"
    )
    write_robustness_figure(
        folder / "robustness.png", res["rows"], list(ctrls), res["traces"], res["t_s"], title
    )
    if not args.no_rrd:
        from twin import viz

        series = {
            f"{c}/draw_{d:03d}": (res["t_s"], tr)
            for d, trs in res["traces"].items()
            for c, tr in trs.items()
        }
        units = {name: f"deg, {name.split('/')[0]}" for name in series}
        viz.record_series(folder / "robustness.rrd", series, units, "true angle")
    if args.json:
        print_json(info)  # timings left out: the JSON is deterministic for a seed
    else:
        print(format_table(res["summary"], args.draws))
        print(f"run folder: {folder}")
        print(
            f"(design {t_design:.1f} s, draws {t_draws:.1f} s on {args.workers} workers)",
            file=sys.stderr,
        )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "robustness",
        help="Monte Carlo: controllers designed on the nominal twin, run on N perturbed twins",
        conflict_handler="resolve",
    )
    add_config_arguments(p)
    add_output_arguments(p)
    add_perturb_argument(p)
    add_smc_argument(p)
    add_pid_tuned_argument(p)
    p.add_argument(
        "--draws",
        type=bounded_int(1, MAX_DRAWS),
        default=50,
        metavar="N",
        help="plant draws (default 50)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    p.add_argument("--workers", type=workers, default=2, help="processes (default 2)")
    p.add_argument(
        "--sensor",
        choices=rb.SENSORS,
        default="ideal",
        help="ideal: the config's sensor; bluetooth: the HC-05 preset's in every draw; mixed:"
        " bluetooth in half of the draws (drawn)",
    )
    p.add_argument(
        "--ranges",
        choices=tuple(rb.RANGE_SETS),
        default="default",
        help="ranges of the draws: default (E 0.8-1.2, damping 0.7-1.3, plate 0.5-1.5, ...) or"
        " wide (E 0.7-1.3, damping 0.55-1.45, plate 0.2-1.8); docs/control.md",
    )
    p.add_argument("--no-pid", action="store_true", help="skip the ZN PID (no ZN experiment)")
    add_cluster_arguments(p)
    p.add_argument(
        "--model",
        metavar="ARX.json",
        help="ARX model for the SMC (default: identified on the nominal twin)",
    )
    p.set_defaults(handler=cmd_robustness)
