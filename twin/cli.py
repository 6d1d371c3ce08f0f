"""The ``twin`` command: simulate, model, identify, compare, sweep, trajectory, emulate, view.

Bad input (a config value out of range, a missing file, a model the controller refuses, a rig
fault) ends with one line on stderr naming what is wrong and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence

from twin import __version__
from twin.cli_config import add_config_arguments

Handler = Callable[[argparse.Namespace], int]


class UserError(Exception):
    """A problem with what the user asked for (one-line message, exit code 2)."""


def _user_error_types() -> tuple[type[BaseException], ...]:
    from controllers.arx_model import ArxModelError
    from controllers.base import ControllerError
    from twin.physics.config import ConfigError
    from twin.plant import PlantError

    types: list[type[BaseException]] = [
        UserError,
        ConfigError,
        ControllerError,
        ArxModelError,
        PlantError,
        FileNotFoundError,
        PermissionError,
    ]
    try:
        from twin.ident import IdentificationError

        types.append(IdentificationError)
    except ImportError:  # pragma: no cover - while the package is being built
        pass
    try:
        from twin.rig import RigError
        from twin.rig.session import SessionAborted

        types += [RigError, SessionAborted]
    except ImportError:  # pragma: no cover
        pass
    return tuple(types)


def _add_output_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument("--out", metavar="DIR", help="run folder (default: runs/<command>-<UTC time>)")
    p.add_argument("--no-rrd", action="store_true", help="do not write the Rerun recording")


def _add_controller_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("controller")
    g.add_argument(
        "--controller",
        default="open",
        choices=("open", "smc", "pid"),
        help="open: plain exhaust; smc: discrete sliding-mode impedance; pid: eq. 17",
    )
    g.add_argument(
        "--model",
        metavar="ARX.json",
        help="ARX model file for the SMC (default: identify one on the twin first)",
    )
    g.add_argument("--m", type=float, default=1.0, help="impedance mass m [-] (default 1)")
    g.add_argument("--b", type=float, default=20.0, help="impedance damping b [1/s] (default 20)")
    g.add_argument("--k", type=float, default=500.0, help="impedance stiffness k_bar [1/s^2] (500)")
    g.add_argument("--k1", type=float, default=None, help="PID k1 [1/s] (default: Ziegler-Nichols)")
    g.add_argument(
        "--k2", type=float, default=None, help="PID k2 [1/s^2] (default: Ziegler-Nichols)"
    )
    g.add_argument(
        "--deadband",
        type=float,
        default=0.0,
        help="PID deadband epsilon on |sigma| [deg/s] (default 0)",
    )
    g.add_argument(
        "--pid-gain",
        type=float,
        default=None,
        help="PID output gain [kPa per deg/s] (default: 0.021 with --k1/--k2, as twin compare;"
        " else Ziegler-Nichols)",
    )
    g.add_argument(
        "--gain-ratio",
        type=float,
        default=None,
        metavar="A",
        help="SMC switching gain ratio G/delta in [0, 1) (default 0.8: closest tracking of the"
        " nominal twin; 0.3 stays robust when the robot differs from its model)",
    )
    g.add_argument(
        "--no-opposite",
        action="store_true",
        help="never inflate the opposite chamber for negative commands",
    )


def build_parser() -> argparse.ArgumentParser:
    from twin import commands

    parser = argparse.ArgumentParser(
        prog="twin", description="softtwin: digital twin of a pneumatic six-chamber soft robot"
    )
    parser.add_argument("--version", action="version", version=f"softtwin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("simulate", help="one deactuation run (open loop or closed loop)")
    add_config_arguments(p)
    _add_controller_arguments(p)
    _add_output_arguments(p)
    p.add_argument(
        "--rig", metavar="PORT", help="run on the serial rig at PORT instead of the twin"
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
    p.set_defaults(handler=commands.cmd_simulate)

    p = sub.add_parser("model", help="derived properties of the model beside beam theory")
    add_config_arguments(p)
    p.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    p.add_argument("--write-asset", metavar="DIR", help="also write the MJCF to DIR/robot.xml")
    p.set_defaults(handler=commands.cmd_model)

    for extra in commands.EXTRA_COMMANDS:
        extra(sub, add_config_arguments, _add_controller_arguments, _add_output_arguments)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    errors = _user_error_types()
    try:
        return int(args.handler(args) or 0)
    except errors as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if isinstance(exc, FileNotFoundError | PermissionError) and exc.filename:
            msg = f"{exc.strerror}: {exc.filename}"
        print(f"twin {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"twin {args.command}: interrupted", file=sys.stderr)
        return 130


def print_json(obj: object) -> None:
    from twin.runlog import _json_default

    json.dump(obj, sys.stdout, indent=2, default=_json_default)
    sys.stdout.write("\n")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
