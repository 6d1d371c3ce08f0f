"""``twin simulate``, ``twin model`` and ``twin view``; the controller and plant the flags name."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from twin.cli.args import (
    add_config_arguments,
    add_controller_arguments,
    add_output_arguments,
    port,
)
from twin.cli.config import config_from_args
from twin.cli.control_args import (
    add_perturb_argument,
    add_pid_tuned_argument,
    add_smc_argument,
    impedance_flags,
    pid_tuned,
    smc_variant,
)
from twin.cli.errors import UserError
from twin.cli.output import print_json, say, track_plant
from twin.experiments.design import ControllerDesign
from twin.experiments.jobs import PID_GAIN_PA_PER_RAD_S
from twin.physics.config import TwinConfig

DEG = math.pi / 180.0


# ---- controllers from the command line -------------------------------------------------------
def controller_params(args: argparse.Namespace) -> dict[str, Any]:
    """Flat controller parameters (SI) from the CLI flags of ``--controller``."""
    if args.controller == "smc":
        p_smc: dict[str, Any] = impedance_flags(args)
        if getattr(args, "gain_ratio", None) is not None:
            p_smc["gain_ratio"] = args.gain_ratio
        p_smc.update(smc_variant(args))
        return p_smc
    if args.controller == "pid":
        tuned = pid_tuned(args)
        if tuned is not None:
            return dict(tuned)
        p: dict[str, Any] = {"epsilon_rad_s": args.deadband * DEG}
        if args.k1 is not None:
            p["k1"] = args.k1
        if args.k2 is not None:
            p["k2"] = args.k2
        if args.pid_gain is not None:
            p["gain_pa_per_rad_s"] = args.pid_gain * 1e3 / DEG
        elif "k1" in p and "k2" in p:
            # the paper's (k1, k2) pairs come with no output gain: the one `twin compare` uses
            p["gain_pa_per_rad_s"] = PID_GAIN_PA_PER_RAD_S
        return p
    return {}


def load_model(path: str) -> Any:
    """The ARX model file ``--model`` names (one-line ArxModelError if it cannot be read)."""
    from controllers.arx_model import ArxModel, ArxModelError

    try:
        return ArxModel.load(path)
    except (OSError, UnicodeDecodeError) as exc:
        what = "is not a text file" if isinstance(exc, UnicodeDecodeError) else exc.strerror
        raise ArxModelError(f"--model {path!r}: {what}; allowed: an arx_model.json") from None


def controller_design(args: argparse.Namespace, cfg: TwinConfig) -> ControllerDesign:
    """The design of ``--controller`` on the twin ``cfg``: ``--model`` if given, else identified."""
    model = load_model(args.model) if getattr(args, "model", None) else None
    return ControllerDesign(cfg, model=model, progress=lambda s: say(args, s))


# ---- plants ---------------------------------------------------------------------------------
def open_plant(
    args: argparse.Namespace, cfg: TwinConfig, folder: Path, chamber: int = 0,
    release_index: int = 0,
):  # fmt: skip
    """(plant, session context, name): the twin, or the rig at ``args.rig``.

    ``release_index``: the row of the release, written in ``rig_stream.csv``'s header as in
    ``timeseries.csv``'s.

    On the rig every sample is appended to ``folder/rig_stream.csv`` as it arrives and the
    session guarantees exhaust-all, a closed port and a finished log (completed, or aborted with
    the reason) whatever happens, SIGTERM included.
    """
    import contextlib

    if getattr(args, "rig", None):
        from twin.cli.rig import open_rig_plant
        from twin.rig.host.session import rig_session
        from twin.viz.live import LivePlantView

        plant = open_rig_plant(
            args.rig, log_dir=folder, chamber=chamber, release_index=release_index,
            tick_phase=getattr(args, "tick_phase", 0.5), pace=getattr(args, "pace", "wall"),
        )  # fmt: skip
        session = rig_session(plant)
        if getattr(args, "serve", False) or getattr(args, "live", False):
            view = LivePlantView(plant, folder, chamber, serve=getattr(args, "serve", False))
            if view.url:
                print(f"live view: {view.url}", file=sys.stderr, flush=True)
            return view, _closing_view(session, view), f"rig {args.rig}"
        return plant, session, f"rig {args.rig}"
    from twin.physics.twin_plant import TwinPlant

    return TwinPlant(cfg), contextlib.nullcontext(), "twin"


def _closing_view(session, view):
    import contextlib

    @contextlib.contextmanager
    def both():
        try:
            with session:
                yield
            if view.url:  # --serve: the viewer stays up with the whole run until Ctrl-C
                import time

                print(f"run done; still serving {view.url} (Ctrl-C to stop)", file=sys.stderr)
                try:
                    while True:
                        time.sleep(0.5)
                except KeyboardInterrupt:
                    pass
        finally:
            view.recorder.close()

    return both()


def plant_opener(args: argparse.Namespace, folder: Path, per_run_folder: bool = False):
    """The ``twin.experiments.deactuation.PlantOpener`` of the flags: the twin (closed after
    the run), or the rig at ``--rig`` inside its session (a live view with ``--serve``), each
    with a progress bar of its periods on a terminal. ``per_run_folder``: each run streams into
    ``folder/<label>`` (compare's runs), else into ``folder``."""
    import contextlib

    @contextlib.contextmanager
    def opener(req):
        where = folder / req.label if per_run_folder else folder
        where.mkdir(parents=True, exist_ok=True)
        plant, session, name = open_plant(args, req.cfg, where, req.chamber, req.release_index)
        tracked = track_plant(plant, req.periods, f"{args.command} {req.label}", args)
        try:
            with session:
                yield tracked, name
        finally:
            if not getattr(args, "rig", None):
                tracked.close()

    return opener


# ---- simulate ------------------------------------------------------------------------------
def cmd_simulate(args: argparse.Namespace) -> int:
    """Parse, run ``twin.experiments.deactuation.Simulation``, write the folder, print."""
    from twin.cli.control_args import perturbations
    from twin.cli.runfolder import new_run_dir, write_run
    from twin.experiments.deactuation import Simulation
    from twin.experiments.metrics import closed_loop_metrics, format_metrics_table

    nominal = config_from_args(args)
    check_on_board_args(args)
    sim = Simulation.prepare(
        nominal, args.controller, controller_params(args), perturbations=perturbations(args),
        model=load_model(args.model) if getattr(args, "model", None) else None,
        opposite=not args.no_opposite, progress=lambda s: say(args, s),
    )  # fmt: skip
    check_on_board_controller(args, sim.controller)
    folder = new_run_dir("simulate", args.out)
    controller_info = write_controller(folder, args.controller, sim.controller, sim.design)
    run = sim.run(plant_opener(args, folder), on_board=args.on_board)
    metrics = closed_loop_metrics(run)
    info = {
        "plant": run.meta["plant"],
        "controller": args.controller,
        "metrics": metrics,
        "run_folder": str(folder),
        "controller_design": controller_info,
        "wall_time_s": run.meta["wall_time_s"],
        "simulated_time_s": float(run.t_s[-1] - run.t_s[0]),
    }
    write_run(folder, run, info, sim.cfg, rrd=not args.no_rrd, name=args.controller)
    if args.json:
        print_json(info)
    else:
        print(format_metrics_table({args.controller: metrics}))
        print(
            f"run folder: {folder}  (timeseries.csv, metrics.json, config.toml"
            f"{'' if args.no_rrd else ', run.rrd'})"
        )
    return 0


def write_controller(folder: Path, kind: str, ctrl: Any, design: ControllerDesign) -> dict:
    """What repeats the controller: its parameters (SI), the ZN gains if tuned, and the SMC's
    ARX model as ``smc_model.json`` (``--model`` reads it back)."""
    import dataclasses

    params = ctrl.params  # every controller's frozen parameter dataclass
    info: dict[str, Any] = {"kind": kind}
    if dataclasses.is_dataclass(params):
        info["params"] = dataclasses.asdict(params)
    if design.tuning is not None:
        info["ziegler_nichols"] = design.zn_summary()
    from controllers.smc_tracking import TrackingSmc

    if isinstance(ctrl, TrackingSmc):  # the tracking SMC: margins and the reachable best
        info["design_report"] = design.tracking_report(ctrl)
    if kind == "smc":  # every SMC holds its ARX model
        ctrl.model.save(folder / "smc_model.json")
        info["model_file"] = "smc_model.json"
    return info


def check_on_board_args(args: argparse.Namespace) -> None:
    """``--on-board`` needs ``--rig`` (one-line error, exit 2)."""
    if getattr(args, "on_board", False) and not getattr(args, "rig", None):
        from twin.rig import RigError

        raise RigError("--on-board needs --rig PORT (the controller runs on the board)")


def check_on_board_controller(args: argparse.Namespace, ctrl: Any) -> None:
    """``--on-board`` with a controller the firmware has no port of: one-line error."""
    if getattr(args, "on_board", False):
        from twin.rig import RigError
        from twin.rig.protocol.image import not_on_board_reason

        why = not_on_board_reason(ctrl)
        if why is not None:
            raise RigError(f"--on-board: {why}")


def add_on_board_arguments(p: argparse.ArgumentParser) -> None:
    """``--on-board`` of simulate / compare with ``--rig`` (the variant: ``--smc``)."""
    p.add_argument(
        "--on-board",
        action="store_true",
        help="with --rig: the board runs the controller (protocol v2); the host designs it,"
        " uploads it, sends the reference, supervises and logs",
    )
    p.add_argument(
        "--tick-phase",
        type=float,
        default=0.5,
        metavar="F",
        help="with --rig: the host acts F of a control period after each telemetry frame"
        " (0 < F < 1; small: a fresher sample, but a frame later than F T is missed)",
    )
    p.add_argument(
        "--pace",
        choices=("wall", "board"),
        default="wall",
        help="with --rig: the host's periods on its own clock (wall: a real rig) or each at"
        " the board's next frame with the tick in the board's time (board: an emulator that"
        " runs behind real time; twin rehearse's default)",
    )


def register_simulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="one deactuation run (open loop or closed loop)")
    add_config_arguments(p)
    add_controller_arguments(p)
    add_pid_tuned_argument(p)
    add_output_arguments(p)
    add_perturb_argument(p)
    add_smc_argument(p)
    p.add_argument(
        "--rig", type=port, metavar="PORT", help="run on the serial rig at PORT instead of the twin"
    )
    p.add_argument(
        "--live",
        action="store_true",
        help="rig runs: also stream every sample to live.rrd as it arrives",
    )
    p.add_argument(
        "--serve",
        action="store_true",
        help="rig runs: serve a live web viewer on 127.0.0.1 (prints its URL)",
    )
    add_on_board_arguments(p)
    p.set_defaults(handler=cmd_simulate)


# ---- model ---------------------------------------------------------------------------------
def cmd_model(args: argparse.Namespace) -> int:
    from twin.physics.body import build_mjcf
    from twin.physics.report import format_model_report, model_report

    cfg = config_from_args(args)
    report = model_report(cfg)
    if args.write_asset:
        out = Path(args.write_asset)
        out.mkdir(parents=True, exist_ok=True)
        (out / "robot.xml").write_text(build_mjcf(cfg))
    if args.json:
        print_json(report)
    else:
        print(format_model_report(report))
    return 0


def register_model(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("model", help="derived properties of the model beside beam theory")
    add_config_arguments(p)
    p.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    p.add_argument("--write-asset", metavar="DIR", help="also write the MJCF to DIR/robot.xml")
    p.set_defaults(handler=cmd_model)


def cmd_view(args: argparse.Namespace) -> int:
    import os

    from twin import viz

    target = Path(args.target)
    if not (target.is_dir() or target.is_file()):
        raise FileNotFoundError(2, "no such run folder or .rrd file", str(target))
    if not args.serve and sys.platform.startswith("linux"):
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise UserError(
                "no display (DISPLAY and WAYLAND_DISPLAY are unset); allowed: a desktop session,"
                f" or twin view --serve {args.target} for a web viewer"
            )
    return viz.view(target, serve=args.serve)


def register_view(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="open a run folder or .rrd in the bundled Rerun viewer")
    p.add_argument("target", metavar="RUN_FOLDER_OR_RRD")
    p.add_argument(
        "--serve",
        action="store_true",
        help="serve a web viewer on 127.0.0.1 until Ctrl-C instead of opening a window",
    )
    p.set_defaults(handler=cmd_view)
