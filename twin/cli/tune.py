"""``twin tune``: tune the PID's free gains over perturbed twins (``twin.experiments.tune``).

Writes ``tuned_pid.json`` in the run folder (and to ``--write FILE`` if given); ``twin simulate
--controller pid``, ``twin compare`` and ``twin robustness`` take it with ``--pid-tuned FILE``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

from twin.cli.args import add_config_arguments, add_output_arguments
from twin.cli.cluster_args import add_cluster_arguments, checked_cluster
from twin.cli.config import config_from_args
from twin.cli.output import print_json, progress
from twin.cli.runfolder import new_run_dir
from twin.experiments import tune as tn
from twin.experiments.robustness import RANGE_SETS
from twin.physics.config import ConfigError

DEG = math.pi / 180.0


def cmd_tune(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    if args.controller != "pid":  # argparse's choices already; kept for the API's sake
        raise ConfigError(f"--controller {args.controller!r}; allowed: pid")
    if args.twins < 1:
        raise ConfigError(f"--twins {args.twins}; allowed: an integer >= 1")
    if args.iterations < 1:
        raise ConfigError(f"--iterations {args.iterations}; allowed: an integer >= 1")
    nominal = config_from_args(args)
    cluster = checked_cluster(args)
    say = (lambda s: None) if args.json else progress
    say(
        f"tuning the PID on {args.twins} twins (sensor {args.sensor}, ranges {args.ranges},"
        f" seed {args.seed}), at most {args.iterations} evaluations"
        + (f", the twin runs on the Ray cluster {cluster}" if cluster else "")
    )
    res = tn.tune_pid(
        nominal,
        args.twins,
        args.iterations,
        args.seed,
        args.sensor,
        args.ranges,
        grid=not args.no_grid,
        progress=say,
        cluster=cluster,
    )
    folder = new_run_dir("tune", args.out)
    path = tn.write_tuned(folder / "tuned_pid.json", res)
    if args.write:
        tn.write_tuned(args.write, res)
    (folder / "config.toml").write_text(nominal.to_toml())
    p = res["params"]
    if args.json:
        print_json({**res, "file": str(path), "run_folder": str(folder)})
    else:
        print(
            f"PID (tuned): k1 {p['k1']:.4g} 1/s, k2 {p['k2']:.4g} 1/s^2,"
            f" gain {p['gain_pa_per_rad_s']:.5g} Pa/(rad/s), deadband {p['epsilon_rad_s']:.4g}"
            f" rad/s; objective {res['objective']:.3f} after {res['evaluations']} evaluations"
        )
        print(
            f"  as flags: --controller pid --k1 {p['k1']:.4g} --k2 {p['k2']:.4g}"
            f" --pid-gain {p['gain_pa_per_rad_s'] * 1e-3 * DEG:.4g}"
            f" --deadband {p['epsilon_rad_s'] / DEG:.4g}   (or --pid-tuned {args.write or path})"
        )
        print(f"run folder: {folder}")
        print(f"(tuning {time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tune",
        help="tune a controller's free gains (the PID's) over perturbed twins",
        conflict_handler="resolve",
    )
    add_config_arguments(p)
    add_output_arguments(p)
    p.add_argument("--controller", choices=("pid",), default="pid", help="what to tune (pid)")
    p.add_argument("--twins", type=int, default=8, metavar="N", help="twins to tune on (8)")
    p.add_argument(
        "--iterations", type=int, default=150, metavar="N", help="objective evaluations (150)"
    )
    p.add_argument(
        "--seed", type=int, default=100, help="seed of the twins (100: not a robustness seed)"
    )
    p.add_argument(
        "--sensor",
        choices=("ideal", "bluetooth", "mixed"),
        default="bluetooth",
        help="sensor of the tuning twins (bluetooth: the realistic HC-05 link)",
    )
    p.add_argument(
        "--ranges", choices=tuple(RANGE_SETS), default="default", help="ranges of the twins"
    )
    p.add_argument("--no-grid", action="store_true", help="skip the coarse grid before the search")
    p.add_argument("--write", metavar="FILE", help="also write the result to FILE")
    add_cluster_arguments(p, batch=False)
    p.set_defaults(handler=cmd_tune)
