"""Options a command would ignore, or that its config cannot honour: refused before it runs.

The config's own values are decided in ``twin.cli.config``; this module holds the rules between
a command's options (which ones exclude each other) and against the config (a setpoint above the
supply). Each raises a one-line error naming the options as typed (``twin.cli.args.given``).
"""

from __future__ import annotations

import argparse

from twin.cli.args import given, refuse_with
from twin.cli.errors import UserError
from twin.ident.data import IdentificationError
from twin.physics.config import TwinConfig


def check_identify(args: argparse.Namespace, cfg: TwinConfig) -> None:
    """Refuse options this run would ignore, and setpoints the supply cannot reach."""
    experiment = ("rig", "excitation", "cycles", "duration", "p_max_kpa", "dt")
    refuse_with(
        args, "data", experiment, "--data refits a recorded log, the other runs an experiment"
    )
    if args.excitation == "cycle" and not args.data:
        for dest in ("duration", "p_max_kpa"):
            if given(args, dest):
                raise UserError(
                    f"{given(args, dest)} with the cycle excitation (--cycles x 2 s at the"
                    " config's actuation pressure); allowed: --excitation prbs or steps"
                )
    elif not args.data:
        refuse_with(args, "cycles", ("duration",), "--duration sets the PRBS/steps length")
    supply = cfg.pneumatics.supply_pressure_pa
    if not args.data and args.excitation != "cycle" and args.p_max_kpa * 1e3 > supply:
        raise IdentificationError(
            f"--p-max-kpa {args.p_max_kpa:g} is above the supply"
            f" (pneumatics.supply_pressure_pa = {supply / 1e3:g} kPa); allowed: 0 < p <="
            f" {supply / 1e3:g} (setpoints the pump cannot reach would be logged as excitation)"
        )


def check_calibrate(args: argparse.Namespace) -> None:
    """``twin calibrate``: ``--cycles`` is what ``--rig`` records, nothing for ``--data``."""
    refuse_with(args, "data", ("cycles",), "--cycles is what --rig records")
