"""The ``twin`` command: simulate, model, identify, compare, sweep, trajectory, emulate, view.

Bad input (a config value out of range, a missing file, a model the controller refuses, a rig
fault) ends with one line on stderr naming what is wrong and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from twin import __version__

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


def build_parser() -> argparse.ArgumentParser:
    from twin.cli import commands, compare, identify, rig, robustness, trajectory

    parser = argparse.ArgumentParser(
        prog="twin", description="softtwin: digital twin of a pneumatic six-chamber soft robot"
    )
    parser.add_argument("--version", action="version", version=f"softtwin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    commands.register_simulate(sub)
    commands.register_model(sub)
    identify.register(sub)
    compare.register(sub)
    robustness.register(sub)
    trajectory.register(sub)
    rig.register_emulate(sub)
    commands.register_view(sub)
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


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
