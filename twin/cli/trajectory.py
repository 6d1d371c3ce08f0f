"""``twin trajectory``: the paper's figure 9 on the twin or the rig, its table, files and figure."""

from __future__ import annotations

import argparse
from typing import Any

from twin.cli.args import add_config_arguments, add_output_arguments, port
from twin.cli.commands import controller_design, open_plant
from twin.cli.config import chamber_index, config_from_args
from twin.cli.control_args import impedance_flags
from twin.cli.output import print_json, say, track_plant
from twin.cli.runfolder import new_run_dir
from twin.experiments.metrics import METRIC_NAMES
from twin.experiments.runlog import RunRecord, write_json
from twin.experiments.trajectory import TrajectorySpec, run_trajectory
from twin.figures.trajectory import tip_path_png
from twin.physics.body import body_names, geometry_meta
from twin.physics.config import TwinConfig


def cmd_trajectory(args: argparse.Namespace) -> int:
    cfg: TwinConfig = config_from_args(args)
    spec = TrajectorySpec(
        chambers=tuple(args.chambers), actuation_pressure_pa=cfg.experiment.actuation_pressure_pa
    )
    controllers: dict[str, Any] = {"open loop": ("open", {})}
    controllers[f"SMC m={args.m:g}, b={args.b:g}, k={args.k:g}"] = (
        "smc",
        impedance_flags(args),
    )
    design = controller_design(args, cfg)
    design.arx_model()
    folder = new_run_dir("trajectory", args.out)
    runs: dict[str, RunRecord] = {}
    for label, (kind, params) in controllers.items():
        say(args, f"trajectory: {label} ...")

        def make(kind=kind, params=params):
            return design.controller(kind, params)

        sub = folder / f"run_{len(runs)}"
        sub.mkdir(exist_ok=True)
        plant, session, _ = open_plant(args, cfg, sub, spec.chambers[0])
        plant = track_plant(plant, None, f"trajectory: {label}", args)
        with session:
            runs[label] = run_trajectory(plant, make, spec, name=label)
        if not args.rig:
            plant.close()
            runs[label].body_names = body_names(cfg)
            runs[label].meta["geometry"] = geometry_meta(cfg)
    summary: dict[str, Any] = {
        "run_folder": str(folder),
        "chambers": list(spec.chambers),
        "runs": {},
    }
    for i, (label, run) in enumerate(runs.items()):
        run.write_csv(folder / f"timeseries_{i}.csv")
        summary["runs"][label] = [
            {
                "chamber": ph["chamber"],
                **{n: ph["metrics"][n] for n in METRIC_NAMES},
                **ph["off_plane"],
            }
            for ph in run.meta["phases"]
        ]
    (folder / "config.toml").write_text(cfg.to_toml())
    tip_path_png(folder / "trajectory.png", runs)
    if not args.no_rrd:
        from twin import viz

        viz.record_runs(folder / "run.rrd", runs)
    write_json(folder / "metrics.json", summary)
    if args.json:
        print_json(summary)
    else:
        for label, rows in summary["runs"].items():
            print(f"{label}:")
            for r in rows:
                print(
                    f"  chamber {r['chamber']}: swing {r['swing_deg']:6.2f} deg, overshoot"
                    f" {r['overshoot_deg']:6.2f} deg, settling {_settling(r['settling_time_s'])},"
                    f" IAE {r['iae_deg_s']:.3f} deg s, off-plane {r['off_plane_deg']:+.2f} deg"
                    f" / {r['off_plane_mm']:+.2f} mm"
                )
        print(
            f"run folder: {folder}  (trajectory.png, metrics.json, timeseries_*.csv"
            f"{'' if args.no_rrd else ', run.rrd'})"
        )
    return 0


def _settling(value: float | None) -> str:
    return "never (still moving at the end)" if value is None else f"{value:.2f} s"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("trajectory", help="figure 9: three chambers actuated and released in turn")
    add_config_arguments(p)
    add_output_arguments(p)
    p.add_argument(
        "--chambers",
        type=chamber_index,
        nargs="+",
        default=[0, 2, 4],
        help="chambers actuated in turn (default 0 2 4)",
    )
    p.add_argument("--m", type=float, default=1.0, help="impedance m (default 1)")
    p.add_argument("--b", type=float, default=25.0, help="impedance b [1/s] (default 25)")
    p.add_argument("--k", type=float, default=500.0, help="impedance k_bar [1/s^2] (default 500)")
    p.add_argument("--model", metavar="ARX.json", help="ARX model (default: identify on the twin)")
    p.add_argument("--rig", type=port, metavar="PORT", help="run on the serial rig at PORT")
    p.set_defaults(handler=cmd_trajectory)
