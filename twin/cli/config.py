"""Command-line options for every config field, generated from the config's metadata.

Each field becomes ``--name-with-dashes`` in its SI unit; a field in pascals also gets a ``-kpa``
flag, one in radians a ``-deg`` flag (the CLI is an edge: people type kPa and degrees there).
``--config FILE.toml`` and ``--preset NAME`` choose the base; flags override it; ``--set KEY=VALUE``
reaches any field by name too.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import MISSING, fields
from typing import Any

from twin.physics.config import PRESETS, SECTIONS, ConfigError, TwinConfig, load_config, preset


def _bool(text: str) -> bool:
    t = text.strip().lower()
    if t in ("1", "true", "yes", "on"):
        return True
    if t in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"{text!r} is not a boolean; allowed: true or false")


def _number(kind: type):
    def parse(text: str) -> Any:
        try:
            return kind(text) if kind is int else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'an integer' if kind is int else 'a number'}"
            ) from None

    return parse


# alternative edge units: suffix in SI name -> (edge suffix, factor SI = factor * edge value)
_EDGE_UNITS = {"_pa": ("_kpa", 1e3, "kPa"), "_rad": ("_deg", math.pi / 180.0, "deg")}


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--preset``, ``--config``, ``--set`` and one flag per config field."""
    g = parser.add_argument_group("robot and simulation config (SI unless the flag says kPa/deg)")
    g.add_argument(
        "--preset",
        default="paper",
        choices=sorted(PRESETS),
        help="named base config (default: paper)",
    )
    g.add_argument("--config", metavar="FILE.toml", help="TOML config file over the preset")
    g.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="override any config key, e.g. --set body.length_m=0.12",
    )
    for section, cls in SECTIONS.items():
        for f in fields(cls):
            md = f.metadata
            default = f.default if f.default is not MISSING else None
            kind = type(default)
            parse = _bool if kind is bool else (str if kind in (str, tuple) else _number(kind))
            dest = f"cfg__{section}__{f.name}"
            flag = "--" + f.name.replace("_", "-")
            help_text = f"{md.get('help', '')} [{md.get('unit', '')}] (default {default})"
            g.add_argument(
                flag,
                dest=dest,
                type=parse,
                default=None,
                help=help_text,
                metavar=md.get("unit", "X").upper() if kind is not bool else "BOOL",
            )
            for si, (edge, factor, unit) in _EDGE_UNITS.items():
                if f.name.endswith(si):
                    edge_name = f.name[: -len(si)] + edge
                    g.add_argument(
                        "--" + edge_name.replace("_", "-"),
                        dest=f"cfgx__{section}__{f.name}__{factor!r}",
                        type=_number(float),
                        default=None,
                        metavar=unit,
                        help=f"{md.get('help', '')} [{unit}]",
                    )


def config_from_args(args: argparse.Namespace) -> TwinConfig:
    """The config the flags describe (raises ConfigError with a one-line message)."""
    cfg = preset(args.preset)
    if args.config:
        cfg = load_config(args.config, base=cfg)
    overrides: dict[str, Any] = {}
    for item in args.set:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}; allowed: KEY=VALUE, e.g. body.length_m=0.12")
        key, text = item.split("=", 1)
        overrides[key.strip()] = _parse_value(text.strip())
    for dest, value in vars(args).items():
        if value is None:
            continue
        if dest.startswith("cfg__"):
            _, section, name = dest.split("__")
            overrides[f"{section}.{name}"] = value
        elif dest.startswith("cfgx__"):
            _, section, name, factor = dest.split("__")
            overrides[f"{section}.{name}"] = value * float(factor)
    return cfg.with_overrides(overrides) if overrides else cfg


def _parse_value(text: str) -> Any:
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text.strip('"')
