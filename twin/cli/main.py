"""The ``twin`` command: simulate, model, identify, compare, sweep, trajectory, emulate, view.

One rule for every subcommand, enforced here rather than in each: bad input (a config value out
of range, a missing or unreadable file, a bad choice, a model the controller refuses, a rig fault)
ends with one line on stderr naming the input, its value and what is allowed, exit code 2, never a
traceback; a run folder the command made is removed if it holds nothing, else marked failed.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from twin import __version__
from twin.cli import signals
from twin.cli.errors import UserError

Handler = Callable[[argparse.Namespace], int]


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (no 30-line usage before them)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        first = message.splitlines()[0] if message else "bad arguments"
        self.exit(2, f"{self.prog}: error: {first} (see {self.prog} --help)\n")


def _user_error_types() -> tuple[type[BaseException], ...]:
    """The project's own error types: what bad input raises. Anything else (a ValueError
    nobody foresaw included) is a bug and keeps its traceback."""
    from controllers.arx_model import ArxModelError
    from controllers.base import ControllerError
    from twin.calibration.log import CalibrationError
    from twin.cli.runfolder import RunFolderError
    from twin.ident import IdentificationError
    from twin.physics.config import ConfigError
    from twin.plant import PlantError
    from twin.rig.host.session import SessionAborted

    # RigError is a PlantError
    return (UserError, ConfigError, ControllerError, ArxModelError, PlantError,
            IdentificationError, CalibrationError, RunFolderError, SessionAborted)  # fmt: skip


def os_error_message(exc: OSError) -> str:
    """``OSError`` as one line naming the file: 'Is a directory: runs/x', 'Read-only ...: /x'."""
    what = exc.strerror or type(exc).__name__
    if exc.filename:
        return f"{what}: {exc.filename}"
    return what if not str(exc) else str(exc).splitlines()[0]


def build_parser() -> argparse.ArgumentParser:
    from twin.cli import (
        calibrate,
        commands,
        compare,
        identify,
        rehearse,
        rig,
        robustness,
        trajectory,
        tune,
    )
    from twin.cli.args import track_given

    parser = OneLineParser(
        prog="twin", description="softtwin: digital twin of a pneumatic six-chamber soft robot"
    )
    parser.add_argument("--version", action="version", version=f"softtwin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    commands.register_simulate(sub)
    commands.register_model(sub)
    identify.register(sub)
    compare.register(sub)
    robustness.register(sub)
    tune.register(sub)
    trajectory.register(sub)
    rig.register_emulate(sub)
    rehearse.register(sub)
    commands.register_view(sub)
    calibrate.register(sub)
    helps = {a.dest: a.help for a in sub._choices_actions}
    for name, p in sub.choices.items():  # a description per subcommand: its one-line help
        if not p.description:
            p.description = helps.get(name)
        _document_defaults(p)
        track_given(p)  # commands refuse options they would ignore (twin.cli.args.given)
    return parser


def _document_defaults(p: argparse.ArgumentParser) -> None:
    """Append '(default: X)' to every option's help that does not name its default."""
    for a in p._actions:
        if not a.help or a.help == argparse.SUPPRESS or "default" in a.help:
            continue
        if (
            a.default is None
            or a.default is False
            or a.default == argparse.SUPPRESS
            or a.nargs == 0
        ):
            continue
        a.help += " (default: %(default)s)"


def _end_workers() -> None:
    """Terminate the worker processes a command started (pools of calibrate, robustness...)."""
    import multiprocessing

    children = multiprocessing.active_children()
    for child in children:
        child.terminate()
    for child in children:
        child.join(timeout=5)
        if child.is_alive():  # pragma: no cover - a worker that ignores SIGTERM
            child.kill()


def main(argv: Sequence[str] | None = None) -> int:
    """The ``twin`` command (exit code). Ctrl-C or SIGTERM at any moment, start-up included,
    ends in one line and exit code 130 (143 for SIGTERM), workers ended, the run folder marked
    ``interrupted``."""
    old = signals.install(defer=True)  # start-up: a signal is held until arm()
    command = "twin"
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help, --version, or a one-line argument error
            return int(exc.code or 0) if not isinstance(exc.code, str) else 2
        command = f"twin {args.command}" if getattr(args, "command", None) else "twin"
        signals.arm()
        return _run(parser, args)
    except KeyboardInterrupt as exc:
        reason = getattr(exc, "reason", "SIGINT (Ctrl-C)")
        _end_workers()
        _finish_interrupted(f"interrupted by {reason}")
        print(f"{command}: interrupted by {reason}", file=sys.stderr)
        return 143 if reason.startswith("SIGTERM") else 130
    finally:
        # in-process (argv given) the caller's handlers come back; as the `twin` program a late
        # signal during the interpreter's exit is ignored (the command is over)
        signals.restore(old, ignore=argv is None)


def _interrupt_in_chain(exc: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt (SIGINT, SIGTERM) ``exc`` was raised from, if any."""
    seen = 0
    cur: BaseException | None = exc
    while cur is not None and seen < 20:
        if isinstance(cur, KeyboardInterrupt):
            return cur
        cur = cur.__cause__ or cur.__context__
        seen += 1
    return None


def _finish_interrupted(reason: str) -> None:
    try:
        from twin.cli import runfolder

        runfolder.finish(False, reason, status="interrupted")
    except Exception:  # pragma: no cover - interrupted while importing it
        pass


def _run(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    from twin.cli import runfolder

    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    errors = _user_error_types()
    runfolder.begin(args.command, overwrite=bool(getattr(args, "overwrite", False)))
    msg = ""
    rc = 2
    try:
        try:
            rc = int(args.handler(args) or 0)
        except Exception as exc:  # a signal inside an import comes out as ImportError
            interrupt = _interrupt_in_chain(exc)
            if interrupt is not None:
                raise interrupt from None
            raise
        return rc
    except KeyboardInterrupt:
        msg = "interrupted"
        raise
    except errors as exc:
        if type(exc).__name__ == "SessionAborted":  # the rig session's SIGTERM
            msg = "interrupted"
            raise signals.Interrupted("SIGTERM") from None
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    except OSError as exc:  # a directory as a file, a read-only --out, a full disk, ...
        msg = os_error_message(exc)
    except UnicodeDecodeError as exc:
        msg = f"not a text file ({exc.reason} at byte {exc.start})"
    except MemoryError:
        msg = "out of memory; allowed: a shorter run (fewer samples)"
    finally:
        if not msg:
            runfolder.finish(rc in (0, 1), f"exit code {rc}")
    runfolder.finish(False, msg)
    _end_workers()
    print(f"twin {args.command}: error: {msg}", file=sys.stderr)
    return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
