"""What each ``twin`` subcommand does (the parser lives in ``twin.cli``)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from twin.cli_config import config_from_args
from twin.physics.config import TwinConfig

DEG = math.pi / 180.0


def _print_json(obj: object) -> None:
    from twin.cli import print_json

    print_json(obj)


def _say(args: argparse.Namespace, text: str) -> None:
    """Human-readable progress: stdout normally, stderr when stdout carries JSON."""
    print(text, file=sys.stderr if getattr(args, "json", False) else sys.stdout, flush=True)


# ---- controllers from the command line -------------------------------------------------------
def controller_params(args: argparse.Namespace) -> dict[str, Any]:
    """Flat controller parameters (SI) from the CLI flags of ``--controller``."""
    if args.controller == "smc":
        p_smc: dict[str, Any] = {"m": args.m, "b": args.b, "k_bar": args.k}
        if getattr(args, "gain_ratio", None) is not None:
            p_smc["gain_ratio"] = args.gain_ratio
        return p_smc
    if args.controller == "pid":
        p: dict[str, Any] = {"epsilon_rad_s": args.deadband * DEG}
        if args.k1 is not None:
            p["k1"] = args.k1
        if args.k2 is not None:
            p["k2"] = args.k2
        if args.pid_gain is not None:
            p["gain_pa_per_rad_s"] = args.pid_gain * 1e3 / DEG
        elif "k1" in p and "k2" in p:
            from twin.compare import PID_GAIN_PA_PER_RAD_S

            # the paper's (k1, k2) pairs come with no output gain: the one `twin compare` uses
            p["gain_pa_per_rad_s"] = PID_GAIN_PA_PER_RAD_S
        return p
    return {}


def build_controller(
    name: str,
    params: dict[str, Any],
    cfg: TwinConfig,
    model=None,
    *,
    allow_negative: bool = True,
    progress=None,
):
    """A controller by name; fills what the user left out (SMC model, PID gains) from the twin."""
    from controllers.registry import build_controller as build

    p = dict(params)
    p_max = cfg.pneumatics.supply_pressure_pa
    if name in ("smc", "pid"):
        p.setdefault("p_max_pa", p_max)
        p.setdefault("allow_negative", allow_negative)
    if name == "smc" and model is None:
        from twin.identify_twin import identify_default_model

        if progress:
            progress("no --model given: identifying an ARX model on the twin first")
        model = identify_default_model(cfg)
    if name == "pid" and not {"k1", "k2", "gain_pa_per_rad_s"} <= set(p):
        from twin.tuning import ziegler_nichols_on_twin

        if progress:
            progress("PID gains not all given: Ziegler-Nichols tuning on the twin")
        zn = ziegler_nichols_on_twin(cfg)
        for key, value in zn.pid_params(cfg.sim.control_period_s).__dict__.items():
            if key in ("k1", "k2", "gain_pa_per_rad_s"):
                p.setdefault(key, value)
    return build(name, dt=cfg.sim.control_period_s, model=model, **p)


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
        from twin.rig.cli import open_rig_plant
        from twin.rig.session import rig_session

        plant = open_rig_plant(
            args.rig, log_dir=folder, chamber=chamber, release_index=release_index
        )
        session = rig_session(plant)
        if getattr(args, "serve", False) or getattr(args, "live", False):
            view = LiveView(plant, folder, chamber, serve=getattr(args, "serve", False))
            if view.url:
                print(f"live view: {view.url}", file=sys.stderr, flush=True)
            return view, _closing_view(session, view), f"rig {args.rig}"
        return plant, session, f"rig {args.rig}"
    from twin.physics.twin_plant import TwinPlant

    return TwinPlant(cfg), contextlib.nullcontext(), "twin"


class LiveView:
    """A plant wrapper that streams every measurement to a live Rerun recording as it arrives.

    For rig runs watched as they happen: ``twin simulate --rig PORT --serve`` serves a web viewer
    on 127.0.0.1 and prints its URL; the samples also go to ``live.rrd`` in the run folder.
    """

    def __init__(self, plant, folder: Path, chamber: int, serve: bool) -> None:
        from twin import viz

        self.plant = plant
        self.control_period_s = plant.control_period_s
        self.n_chambers = plant.n_chambers
        self._chamber = chamber
        self._command = 0.0
        self.recorder = viz.LiveRecorder(name="rig", chunk=5)
        self.url = self.recorder.open(folder / "live.rrd", serve=serve, web=serve)

    def reset(self, initial):
        m = self.plant.reset(initial)
        self.recorder.event(m.t_s, "reset done")
        return self._log(m)

    def write(self, command) -> None:
        from controllers.chamber_map import ChamberMap

        if command.mode.value == "pressure":
            self._command = ChamberMap(self._chamber).signed_input(command.values)
        self.plant.write(command)

    def advance(self) -> None:
        self.plant.advance()

    def read(self):
        return self._log(self.plant.read())

    def close(self) -> None:
        try:
            self.plant.close()
        finally:
            self.recorder.close()

    def __getattr__(self, name: str):
        return getattr(self.plant, name)

    def _log(self, m):
        self.recorder.log_measurement(m, chamber=self._chamber, reference_rad=0.0,
                                      command_pa=self._command, signals={})  # fmt: skip
        if not m.fresh:
            self.recorder.event(m.t_s, "stale sensor sample (held)")
        return m


def _closing_view(session, view):
    import contextlib

    @contextlib.contextmanager
    def both():
        try:
            with session:
                yield
        finally:
            view.recorder.close()

    return both()


def cmd_emulate(args: argparse.Namespace) -> int:
    from twin.rig.cli import run_emulate

    return run_emulate(args)


def register_emulate(sub, *_: object) -> None:
    from twin.rig.cli import add_emulate_arguments

    p = sub.add_parser("emulate", help="virtual rig on a pseudo-terminal, the twin behind it")
    add_emulate_arguments(p)
    p.set_defaults(handler=cmd_emulate)


# ---- simulate ------------------------------------------------------------------------------
def cmd_simulate(args: argparse.Namespace) -> int:
    from controllers.arx_model import ArxModel
    from twin.experiment import DeactuationSpec, run_deactuation
    from twin.metrics import deactuation_metrics, format_metrics_table
    from twin.physics.body import body_names, geometry_meta
    from twin.runfolder import new_run_dir, write_run

    cfg = config_from_args(args)
    model = ArxModel.load(args.model) if args.model else None
    ctrl = build_controller(
        args.controller,
        controller_params(args),
        cfg,
        model,
        allow_negative=not args.no_opposite,
        progress=lambda s: _say(args, s),
    )
    spec = DeactuationSpec.from_config(cfg.experiment, opposite_chamber=not args.no_opposite)
    folder = new_run_dir("simulate", args.out)
    n_pre = round(spec.pre_release_s / cfg.sim.control_period_s)  # run_deactuation's release row
    plant, session, plant_name = open_plant(args, cfg, folder, spec.chamber, n_pre)
    with session:
        run = run_deactuation(
            plant, ctrl, spec, record_bodies=not args.rig,
            meta={"plant": plant_name, "controller": args.controller,
                  "controller_params": controller_params(args)},
        )  # fmt: skip
    if not args.rig:
        plant.close()
        run.body_names = body_names(cfg)
        run.meta["geometry"] = geometry_meta(cfg)
    _attach_impedance_reference(run, args)
    metrics = deactuation_metrics(run.t_s, run.signed_angle_rad, run.release_index)
    info = {
        "plant": plant_name,
        "controller": args.controller,
        "metrics": metrics,
        "run_folder": str(folder),
        "wall_time_s": run.meta["wall_time_s"],
        "simulated_time_s": float(run.t_s[-1] - run.t_s[0]),
    }
    write_run(folder, run, info, cfg, rrd=not args.no_rrd, name=args.controller)
    if args.json:
        _print_json(info)
    else:
        print(format_metrics_table({args.controller: metrics}))
        print(
            f"run folder: {folder}  (timeseries.csv, metrics.json, config.toml"
            f"{'' if args.no_rrd else ', run.rrd'})"
        )
    return 0


def _attach_impedance_reference(run, args: argparse.Namespace) -> None:
    if args.controller == "smc":
        from twin.experiment import impedance_reference

        run.impedance_reference_rad = impedance_reference(run, args.m, args.b, args.k)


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
        _print_json(report)
    else:
        print(format_model_report(report))
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    from twin import viz

    return viz.view(Path(args.target), serve=args.serve)


def register_view(sub, *_: object) -> None:
    p = sub.add_parser("view", help="open a run folder or .rrd in the bundled Rerun viewer")
    p.add_argument("target", metavar="RUN_FOLDER_OR_RRD")
    p.add_argument(
        "--serve",
        action="store_true",
        help="serve a web viewer on 127.0.0.1 instead of opening a window",
    )
    p.set_defaults(handler=cmd_view)


def _extra_commands() -> list:
    from twin import compare, identify_twin, trajectory

    return [
        identify_twin.register,
        compare.register,
        trajectory.register,
        register_emulate,
        register_view,
    ]


EXTRA_COMMANDS = _extra_commands()
