"""Options shared by several ``twin`` subcommands (output, controller; config in ``config``)."""

from __future__ import annotations

import argparse

from twin.cli.config import add_config_arguments

__all__ = ["add_config_arguments", "add_controller_arguments", "add_output_arguments"]


def add_output_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument("--out", metavar="DIR", help="run folder (default: runs/<command>-<UTC time>)")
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
