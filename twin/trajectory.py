"""``twin trajectory``: the paper's figure 9, three chambers actuated and deactuated in turn.

Each phase inflates one chamber to the actuation pressure (pressure mode), holds it, then releases
it under a controller acting in that chamber's bending plane: the signed angle is the tilt
projected on the plane of the chamber being released, positive commands re-inflate it and
negative ones inflate the opposite chamber. The whole sequence runs once with plain exhaust and
once with impedance control, on the twin or the rig; the 3D tip path and per-deactuation metrics
go to the recording and a PNG.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controllers.chamber_map import ChamberMap
from twin.experiment import RunRecorder, accepts_applied_input, controller_step, signed_pressure
from twin.metrics import METRIC_NAMES, deactuation_metrics
from twin.physics.config import TwinConfig
from twin.plant import N_CHAMBERS, Command, InitialState, Plant
from twin.runlog import RunRecord
from twin.viz_geometry import plate_normals


@dataclass(frozen=True)
class TrajectorySpec:
    """The sequence (SI units)."""

    chambers: tuple[int, ...] = (0, 2, 4)
    actuation_pressure_pa: float = 35e3
    inflate_s: float = 1.2  # pressure mode toward the actuation pressure, then held
    ramp_s: float = 0.5  # the setpoint rises linearly over this time
    release_s: float = 1.4  # under the controller

    def __post_init__(self) -> None:
        for c in self.chambers:
            if not 0 <= c < N_CHAMBERS:
                raise ValueError(f"chambers = {list(self.chambers)}; allowed: values 0..5")
        if not self.chambers:
            raise ValueError("chambers = []; allowed: at least one chamber")


def run_trajectory(plant: Plant, make_controller, spec: TrajectorySpec, *, name: str) -> RunRecord:
    """Run the sequence; ``make_controller()`` gives a fresh controller for each release."""
    ts = plant.control_period_s
    n_inf, n_rel = round(spec.inflate_s / ts), round(spec.release_s / ts)
    total = len(spec.chambers) * (n_inf + n_rel) + 1
    poses = getattr(plant, "body_poses", None)
    rec = RunRecorder(total, poses()[0].shape[0] if poses else 0)
    phases: list[dict[str, Any]] = []
    events: list[tuple[float, str]] = []
    m = plant.reset(InitialState(settle_s=0.5))

    def record(m, chamber: int, u: float) -> None:
        rec.add(m, chamber, 0.0, u, {}, poses() if poses else None)

    try:
        for c in spec.chambers:
            target = np.zeros(N_CHAMBERS)
            target[c] = spec.actuation_pressure_pa
            n_ramp = max(1, round(spec.ramp_s / ts))
            for j in range(n_inf):
                # ramp the setpoint: a step would ring the body before it is released
                setpoint = target * min(1.0, (j + 1) / n_ramp)
                record(m, c, float(setpoint[c]))
                plant.write(Command.pressures(setpoint))
                plant.advance()
                m = plant.read()
            ctrl, cmap = make_controller(), ChamberMap(c)
            theta0 = m.signed_angle_rad(c)
            ctrl.reset(theta0, float(m.pressure_pa[c]))
            phases.append({"chamber": c, "release_index": rec.k})
            events.append((m.t_s, f"release chamber {c} at {math.degrees(theta0):.2f} deg"))
            feed, p_prev = accepts_applied_input(ctrl), None
            for _ in range(n_rel):
                u = controller_step(ctrl, m, c, True, p_prev, feed=feed)
                record(m, c, u)
                plant.write(Command.pressures(cmap.pressures(u)))
                p_prev = signed_pressure(m.pressure_pa, c)
                plant.advance()
                m = plant.read()
        record(m, spec.chambers[-1], 0.0)
    except BaseException:
        plant.write(Command.exhaust_all())
        raise
    for ph in phases:
        i0 = ph["release_index"]
        i1 = min(i0 + n_rel, rec.k - 1)
        ph["end_index"] = i1
        ph["metrics"] = deactuation_metrics(rec.t[i0 : i1 + 1], rec.signed[i0 : i1 + 1])
    return rec.record(ts, spec.chambers[0], phases[0]["release_index"], events=events,
                      meta={"name": name, "phases": phases})  # fmt: skip


def tip_path_png(path: Path, runs: dict[str, RunRecord]) -> Path:
    """The plate centre's path for each run (the paper's figure 9): 3D on top, the top view of
    the releases below; the motion after each release (the vibration) in red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(runs)
    fig = plt.figure(figsize=(5.5 * n, 9))
    for i, (name, run) in enumerate(runs.items()):
        if run.body_pos is not None:
            tip = run.body_pos[:, -1, :] * 1e3
        else:  # rig: a pointer of the body's length along the plate normal
            tip = plate_normals(run.angle_rad, run.direction_rad) * 100
        releases = [ph["release_index"] for ph in run.meta["phases"]]
        ends = [ph["end_index"] + 1 for ph in run.meta["phases"]]
        ax = fig.add_subplot(2, n, i + 1, projection="3d")
        ax.plot(tip[:, 0], tip[:, 1], tip[:, 2], lw=0.7, color="C0")
        top = fig.add_subplot(2, n, n + i + 1)
        for i0, i1 in zip(releases, ends, strict=True):
            seg = tip[i0:i1]
            ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], lw=1.2, color="C3")
            top.plot(seg[:, 0], seg[:, 1], lw=1.0, color="C3")
            top.scatter(*seg[0, :2], s=12, color="k")
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_zlabel("z [mm]")
        top.set_aspect("equal", adjustable="datalim")  # an in-plane path has no y extent
        top.grid(alpha=0.3)
        top.set_xlabel("x [mm]")
        top.set_ylabel("y [mm]")
        over = ", ".join(f"{ph['metrics']['overshoot_deg']:.1f}" for ph in run.meta["phases"])
        ax.set_title(f"{name}\ntip path; red: after each release", fontsize=9)
        top.set_title(f"top view of the releases; overshoot [deg]: {over}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def cmd_trajectory(args: argparse.Namespace) -> int:
    from twin.cli_config import config_from_args
    from twin.commands import _print_json, _say, build_controller, open_plant
    from twin.physics.body import body_names, geometry_meta
    from twin.runfolder import new_run_dir

    cfg: TwinConfig = config_from_args(args)
    spec = TrajectorySpec(
        chambers=tuple(args.chambers), actuation_pressure_pa=cfg.experiment.actuation_pressure_pa
    )
    controllers: dict[str, Any] = {"open loop": ("open", {})}
    controllers[f"SMC m={args.m:g} b={args.b:g} k={args.k:g}"] = (
        "smc",
        {"m": args.m, "b": args.b, "k_bar": args.k},
    )
    model = None
    if args.model:
        from controllers.arx_model import ArxModel

        model = ArxModel.load(args.model)
    if model is None:
        from twin.identify_twin import identify_default_model

        _say(args, "no --model given: identifying an ARX model on the twin first")
        model = identify_default_model(cfg)
    folder = new_run_dir("trajectory", args.out)
    runs: dict[str, RunRecord] = {}
    for label, (kind, params) in controllers.items():
        _say(args, f"trajectory: {label} ...")

        def make(kind=kind, params=params):
            return build_controller(kind, params, cfg, model)

        sub = folder / f"run_{len(runs)}"
        sub.mkdir(exist_ok=True)
        plant, session, _ = open_plant(args, cfg, sub, spec.chambers[0])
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
            {"chamber": ph["chamber"], **{n: ph["metrics"][n] for n in METRIC_NAMES}}
            for ph in run.meta["phases"]
        ]
    (folder / "config.toml").write_text(cfg.to_toml())
    tip_path_png(folder / "trajectory.png", runs)
    if not args.no_rrd:
        from twin import viz

        viz.record_runs(folder / "run.rrd", runs)
    from twin.runlog import write_json

    write_json(folder / "metrics.json", summary)
    if args.json:
        _print_json(summary)
    else:
        for label, rows in summary["runs"].items():
            print(f"{label}:")
            for r in rows:
                print(
                    f"  chamber {r['chamber']}: swing {r['swing_deg']:6.2f} deg, overshoot"
                    f" {r['overshoot_deg']:6.2f} deg, settling {r['settling_time_s']:.2f} s,"
                    f" IAE {r['iae_deg_s']:.3f} deg s"
                )
        print(
            f"run folder: {folder}  (trajectory.png, metrics.json, timeseries_*.csv"
            f"{'' if args.no_rrd else ', run.rrd'})"
        )
    return 0


def register(sub, add_config_arguments, add_controller_arguments, add_output_arguments) -> None:
    p = sub.add_parser("trajectory", help="figure 9: three chambers actuated and released in turn")
    add_config_arguments(p)
    add_output_arguments(p)
    p.add_argument(
        "--chambers",
        type=int,
        nargs="+",
        default=[0, 2, 4],
        help="chambers actuated in turn (default 0 2 4)",
    )
    p.add_argument("--m", type=float, default=1.0, help="impedance m (default 1)")
    p.add_argument("--b", type=float, default=25.0, help="impedance b [1/s] (default 25)")
    p.add_argument("--k", type=float, default=500.0, help="impedance k_bar [1/s^2] (default 500)")
    p.add_argument("--model", metavar="ARX.json", help="ARX model (default: identify on the twin)")
    p.add_argument("--rig", metavar="PORT", help="run on the serial rig at PORT")
    p.set_defaults(handler=cmd_trajectory)
