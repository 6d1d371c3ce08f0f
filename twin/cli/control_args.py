"""Options shared by simulate, compare, sweep and robustness: ``--perturb`` and ``--smc``."""

from __future__ import annotations

import argparse
import math
from typing import Any

from twin.experiments.design import DEFAULT_SMC_VARIANT, SMC_VARIANTS
from twin.experiments.perturb import ALIASES, Perturbation, parse_all
from twin.physics.config import ConfigError

PERTURB_HELP = (
    "run on a perturbed plant, the controllers designed on the nominal twin:"
    " SECTION.KEY=+-X%% (relative) or SECTION.KEY=VALUE (absolute, SI) for any config key,"
    f" or an alias ({', '.join(ALIASES)}); repeatable, combined in order"
)


def add_perturb_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--perturb", action="append", default=[], metavar="KEY=+-X%", help=PERTURB_HELP)


def add_smc_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--smc",
        choices=SMC_VARIANTS,
        default=DEFAULT_SMC_VARIANT,
        help="SMC law: tracking (model feedforward along eq. 7 plus a boundary-layer sliding"
        " mode, docs/control.md), robust (the earlier default) or paper (eqs. 3, 8, 11-13, 15"
        " exactly, G/delta = 0.8)",
    )


def perturbations(args: argparse.Namespace) -> list[Perturbation]:
    """The parsed ``--perturb`` options (ConfigError: one line)."""
    return parse_all(getattr(args, "perturb", None))


def smc_variant(args: argparse.Namespace) -> dict[str, str]:
    """``{"variant": ...}`` for the SMC parameters (``--smc``, default tracking)."""
    return {"variant": getattr(args, "smc", DEFAULT_SMC_VARIANT)}


def add_pid_tuned_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--pid-tuned",
        metavar="FILE",
        help="a twin tune result (tuned_pid.json): its PID runs as 'pid_tuned' beside ZN"
        " (simulate: the PID's gains)",
    )


def pid_tuned(args: argparse.Namespace) -> dict[str, float] | None:
    """The tuned PID gains (SI) of ``--pid-tuned FILE``, or None (ConfigError: one line)."""
    path = getattr(args, "pid_tuned", None)
    if path is None:
        return None
    from twin.experiments.tune import load_tuned

    return load_tuned(path)


def impedance_flags(args: argparse.Namespace) -> dict[str, Any]:
    """``{"m", "b", "k_bar"}`` from ``--m``, ``--b``, ``--k`` (eq. 16's target impedance), each
    checked here so that an error names the flag the user typed (ConfigError: one line)."""
    out = {}
    for flag, key, lo_open in (("--m", "m", True), ("--b", "b", False), ("--k", "k_bar", False)):
        v = float(getattr(args, flag[2:]))
        if not math.isfinite(v) or v < 0 or (lo_open and v == 0):
            allowed = "> 0" if lo_open else ">= 0"
            raise ConfigError(f"{flag} {v:g}: impedance {key} = {v:g}; allowed: finite, {allowed}")
        out[key] = v
    return out
