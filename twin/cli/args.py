"""Options shared by several ``twin`` subcommands (output, controller; config in ``config``)."""

from __future__ import annotations

import argparse
import os
from typing import Any

from twin.cli.config import add_config_arguments

__all__ = [
    "add_config_arguments",
    "add_controller_arguments",
    "add_output_arguments",
    "bounded_int",
    "given",
    "out_dir",
    "port",
    "refuse_with",
    "track_given",
    "workers",
]


def port(text: str) -> str:
    """An ``argparse`` type: a serial port path (an empty one would silently mean the twin)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"{text!r}; allowed: a serial port, e.g. /dev/ttyACM0")
    return text


def out_dir(text: str) -> str:
    """An ``argparse`` type: a run folder (an empty one would mean the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"{text!r}; allowed: a folder path, e.g. runs/x")
    return text


def bounded_int(lo: int, hi: int):
    """An ``argparse`` type: an integer within lo..hi (the error names the range)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{text!r}; allowed: an integer {lo}..{hi}")
        return v

    return parse


def cpu_count() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def workers(text: str) -> int:
    """An ``argparse`` type: worker processes, 1..the CPUs here (more only slow the run)."""
    return bounded_int(1, max(2, cpu_count()))(text)


class _Given(argparse.Action):
    """Mixed into every option's action: records which options the user typed."""

    def __call__(self, parser: Any, namespace: Any, values: Any, option_string: Any = None):
        typed = getattr(namespace, "_given", None)
        if typed is None:
            typed = {}
            namespace._given = typed
        typed.setdefault(self.dest, option_string)
        super().__call__(parser, namespace, values, option_string)  # type: ignore[misc]


def track_given(p: argparse.ArgumentParser) -> None:
    """Make ``p`` remember the options given on the command line (``given``)."""
    for a in p._actions:
        if a.option_strings and not isinstance(a, _Given):
            a.__class__ = type("Given" + type(a).__name__, (_Given, type(a)), {})


def given(args: argparse.Namespace, dest: str) -> str | None:
    """The option string the user typed for ``dest``, or None (left at its default)."""
    return (getattr(args, "_given", None) or {}).get(dest)


def refuse_with(args: argparse.Namespace, dest: str, others: tuple[str, ...], why: str) -> None:
    """A one-line error if option ``dest`` was given with any of ``others`` (it would ignore
    them). ``why`` says what ``dest`` does instead."""
    from twin.cli.errors import UserError

    if not given(args, dest):
        return
    for other in others:
        flag = given(args, other)
        if flag:
            raise UserError(f"{given(args, dest)} and {flag} both given ({why}); allowed: one")


def add_output_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument(
        "--out", type=out_dir, metavar="DIR", help="run folder (default: runs/<command>-<UTC time>)"
    )
    p.add_argument("--no-rrd", action="store_true", help="do not write the Rerun recording")
    p.add_argument("--overwrite", action="store_true", help="allow --out to be a non-empty folder")


def add_controller_arguments(p: argparse.ArgumentParser) -> None:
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
        help="SMC switching gain ratio G/delta in [0, 1) (default: 0.3 robust, 0.8 paper; 0.8"
        " tracks the nominal twin closer, 0.3 stays robust when the robot differs from its model)",
    )
    g.add_argument(
        "--no-opposite",
        action="store_true",
        help="never inflate the opposite chamber for negative commands",
    )
