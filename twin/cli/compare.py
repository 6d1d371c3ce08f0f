"""``twin compare`` and ``twin sweep``: options, the console table, the run folder, the figure."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

from twin.cli.args import add_config_arguments, add_output_arguments, port
from twin.cli.cluster_args import add_cluster_arguments, checked_cluster
from twin.cli.config import config_from_args
from twin.cli.control_args import (
    add_perturb_argument,
    add_pid_tuned_argument,
    add_smc_argument,
    impedance_flags,
    perturbations,
    pid_tuned,
    smc_variant,
)
from twin.cli.output import job_progress, print_json
from twin.cli.output import progress as _progress
from twin.cli.runfolder import new_run_dir
from twin.experiments.jobs import (
    PID_GAIN_PA_PER_RAD_S,
    check_finite,
    compare_jobs,
    design,
    metrics_of,
    perturbed,
    run_all,
    sweep_jobs,
)
from twin.experiments.perturb import describe_all
from twin.experiments.runlog import RunRecord
from twin.figures.deactuation import write_figure
from twin.physics.config import PRESETS, ConfigError, TwinConfig

DEG = math.pi / 180.0


def write_folder(
    folder: Path,
    runs: dict[str, RunRecord],
    metrics: dict[str, dict[str, Any]],
    info: dict[str, Any],
    cfg: TwinConfig,
    rrd: bool,
) -> None:
    from twin.experiments.runlog import write_json

    folder.mkdir(parents=True, exist_ok=True)
    for name, r in runs.items():
        r.write_csv(folder / f"{name}.csv")
    write_json(folder / "metrics.json", {**info, "metrics": metrics})
    (folder / "config.toml").write_text(cfg.to_toml())
    if rrd:
        from twin import viz

        viz.record_runs(folder / "run.rrd", runs)


def format_table(metrics: dict[str, dict[str, Any]]) -> str:
    from twin.experiments.metrics import HISTOGRAM_EDGES_DEG, format_metrics_table

    lines = [
        format_metrics_table(metrics),
        "",
        f"histogram_counts (deg bins {HISTOGRAM_EDGES_DEG[0]:g}..{HISTOGRAM_EDGES_DEG[-1]:g}):",
    ]
    width = max(len(k) for k in metrics)
    for name, mt in metrics.items():
        lines.append(f"{name.ljust(width)}  " + " ".join(f"{c:3d}" for c in mt["histogram_counts"]))
    return "\n".join(lines)


def _finish(args, kind: str, runs, cfg_plant, info, title, folder: Path | None = None) -> int:
    """Metrics, run folder (``folder`` when the rig runs created it already), figure, output."""
    for label, r in runs.items():
        check_finite(label, r)
    metrics = metrics_of(runs)
    folder = new_run_dir(kind, args.out) if folder is None else folder
    info = {**info, "run_folder": str(folder), "figure": str(folder / f"{kind}.png")}
    write_folder(folder, runs, metrics, info, cfg_plant, rrd=not args.no_rrd)
    write_figure(folder / f"{kind}.png", runs, metrics, title)
    if args.json:
        print_json({**info, "metrics": metrics})
    else:
        print(format_table(metrics))
        print(f"run folder: {folder}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from twin.cli.commands import check_on_board_args

    t0 = time.perf_counter()
    nominal = config_from_args(args)
    check_on_board_args(args)
    cluster = checked_cluster(args)  # a bad address fails before the design
    if cluster and args.rig:
        raise ConfigError(f"--cluster {cluster} with --rig; allowed: one of them (the rig is here)")
    perturbs = perturbations(args)
    plant_cfg = perturbed(nominal, perturbs)
    tuned = pid_tuned(args)  # a bad file fails before the design work
    if args.model:
        from controllers.arx_model import ArxModel

        model = ArxModel.load(args.model)
        _, zn = design(nominal, False, True, _progress)
    else:
        model, zn = design(nominal, True, True, _progress, variant=args.smc)
    assert zn is not None
    which = "nominal" if nominal == PRESETS.get(nominal.name) else "given"
    _progress(
        f"ZN on the {which} twin: Ku = {zn['ku_pa_per_rad'] * DEG / 1e3:.3g} kPa/deg,"
        f" Tu = {zn['tu_s']:.3g} s"
    )
    _progress(
        f"running {6 + bool(tuned)} deactuations"
        + (f" on the perturbed twin {args.perturb}" if perturbs else "")
    )
    extra = smc_variant(args)
    if args.gain_ratio is not None:
        extra["gain_ratio"] = args.gain_ratio
    jobs = compare_jobs(plant_cfg, model, zn, smc_extra=extra, tuned=tuned)
    folder = None
    if args.rig:  # the rig runs stream into the run folder: it exists before they start
        from twin.cli.commands import plant_opener

        folder = new_run_dir("compare", args.out)
        opener = plant_opener(args, folder, per_run_folder=True)
        runs = run_all(jobs, _progress, opener=opener, on_board=bool(args.on_board))
    else:
        runs = run_all(jobs, job_progress(len(jobs), "compare", args), cluster=cluster)
    info = {
        "command": "compare",
        "plant": f"rig {args.rig}" if args.rig else "twin",
        "perturb": describe_all(perturbs),
        "smc": args.smc,
        "zn": zn,
        "pid_gain_pa_per_rad_s": PID_GAIN_PA_PER_RAD_S,
        "pid_tuned": tuned,
        "smc_model": {"A": model.A.tolist(), "B": model.B.tolist()},
        "wall_time_s": time.perf_counter() - t0,
    }
    title = "deactuation: figure 8" + (
        f" (perturbed: {', '.join(args.perturb)})" if perturbs else ""
    )
    return _finish(args, "compare", runs, plant_cfg, info, title, folder)


def cmd_sweep(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    nominal = config_from_args(args)
    cluster = checked_cluster(args)  # a bad address fails before the design
    plant_cfg = perturbed(nominal, perturbations(args))
    values = [float(v) for v in args.values]
    impedance = impedance_flags(args)  # refused before the design's identification runs
    if not values or not all(math.isfinite(v) and v >= 0 for v in values):
        raise ConfigError(f"--values {args.values}; allowed: one or more finite numbers >= 0")
    if args.param == "initial":
        sup = plant_cfg.pneumatics.supply_pressure_pa
        values = [v * 1e3 for v in values]  # kPa on the command line
        if not all(0 < v <= sup for v in values):
            raise ConfigError(
                f"--values {args.values} kPa; allowed: > 0 and <= the supply {sup / 1e3:g} kPa"
            )
        model = None
    else:
        model, _ = design(nominal, True, False, _progress, variant=args.smc)
    base = {**impedance, **smc_variant(args)}
    where = f" on the Ray cluster {cluster}" if cluster else ""
    _progress(f"running {len(values)} deactuations{where}, {args.param} = {args.values}")
    jobs = sweep_jobs(plant_cfg, args.param, values, model, base)
    runs = run_all(jobs, job_progress(len(jobs), "sweep", args), cluster=cluster)
    info = {
        "command": "sweep",
        "param": args.param,
        "values": values,
        "base": base,
        "perturb": describe_all(perturbations(args)),
        "wall_time_s": time.perf_counter() - t0,
    }
    title = f"deactuation: figure 7, {args.param} varied"
    return _finish(args, "sweep", runs, plant_cfg, info, title)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare", help="figure 8: open loop, SMC and PID on one twin", conflict_handler="resolve"
    )
    add_config_arguments(p)
    add_output_arguments(p)
    add_perturb_argument(p)
    add_smc_argument(p)
    add_pid_tuned_argument(p)
    p.add_argument(
        "--rig", type=port, metavar="PORT", help="run the same controllers on the rig at PORT"
    )
    from twin.cli.commands import add_on_board_arguments

    add_on_board_arguments(p)
    p.add_argument(
        "--gain-ratio",
        type=float,
        default=None,
        metavar="A",
        help="SMC switching gain ratio G/delta in [0, 1) (default: 0.3 robust, 0.8 paper;"
        " 0.8 tracks the nominal twin closer, 0.3 stays robust on a perturbed one)",
    )
    p.add_argument(
        "--model",
        metavar="ARX.json",
        help="ARX model for the SMC (default: identified on the nominal twin)",
    )
    add_cluster_arguments(p, batch=False)
    p.set_defaults(handler=cmd_compare)

    s = sub.add_parser(
        "sweep",
        help="figure 7: one impedance parameter (or the initial actuation) varied",
        conflict_handler="resolve",
    )
    add_config_arguments(s)
    add_output_arguments(s)
    s.add_argument(
        "--param",
        required=True,
        choices=("m", "b", "k", "initial"),
        help="m, b, k (impedance, SMC) or initial (open loop, actuation pressure)",
    )
    s.add_argument(
        "--values",
        required=True,
        nargs="+",
        type=float,
        metavar="V",
        help="values of the parameter (initial: actuation pressures in kPa)",
    )
    s.add_argument("--m", type=float, default=1.0, help="impedance m of the other runs (1)")
    s.add_argument("--b", type=float, default=20.0, help="impedance b [1/s] (20)")
    s.add_argument("--k", type=float, default=500.0, help="impedance k_bar [1/s^2] (500)")
    add_perturb_argument(s)
    add_smc_argument(s)
    add_cluster_arguments(s, batch=False)
    s.set_defaults(handler=cmd_sweep)
