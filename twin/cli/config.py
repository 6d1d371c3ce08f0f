"""Command-line options for every config field, generated from the config's metadata.

Each field becomes ``--name-with-dashes`` in its SI unit; a field in pascals also gets a ``-kpa``
flag, one in radians a ``-deg`` flag (the CLI is an edge: people type kPa and degrees there).
``--config FILE.toml`` and ``--preset NAME`` choose the base; flags override it; ``--set KEY=VALUE``
reaches any field by name too.
"""

from __future__ import annotations

import argparse
import math
import re
from dataclasses import MISSING, fields
from typing import Any

from twin.physics.config import (
    PRESETS,
    SECTIONS,
    ConfigError,
    TwinConfig,
    all_keys,
    load_config,
    preset,
)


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


def chamber_index(text: str) -> int:
    """An ``argparse`` type: a chamber index 0..5."""
    try:
        v = int(text)
    except ValueError:
        v = -1
    if not 0 <= v <= 5:
        raise argparse.ArgumentTypeError(f"chamber {text!r}; allowed: an integer 0..5")
    return v


def edge_unit(name: str, unit: str) -> tuple[str, str, float] | None:
    """(edge flag name, edge unit, factor) of a field in pascals or radians, else None.

    SI value = factor * edge value. The factor follows where the SI unit sits: a field in Pa takes
    kPa (x 1e3); one per pascal (``m^3/(s Pa)``, ``m^3/Pa``) takes ``.../kPa`` (x 1e-3).
    """
    for suffix, si, edge, scale in (("_pa", "Pa", "kPa", 1e3), ("_rad", "rad", "deg", None)):
        if not name.endswith(suffix):
            continue
        scale = math.pi / 180.0 if scale is None else scale
        per = re.search(rf"/\(?[^/]*\b{si}\b", unit) is not None
        factor = 1.0 / scale if per else scale
        edge_name = name[: -len(suffix)] + "_" + edge.lower()
        return edge_name, re.sub(rf"\b{si}\b", edge, unit), factor
    return None


class _HelpConfig(argparse.Action):
    """``--help-config``: every config flag with its unit, default and range, then exit."""

    def __init__(self, option_strings: list[str], dest: str, **kw: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kw)

    def __call__(self, parser: argparse.ArgumentParser, *args: Any, **kw: Any) -> None:
        print(config_help())
        parser.exit(0)


def config_help() -> str:
    """The config flags as text, by section (what ``--help-config`` prints)."""
    lines = [
        "config flags (SI unless the flag says kPa/deg; any key also as --set SECTION.KEY=VALUE):"
    ]
    for section, cls in SECTIONS.items():
        lines.append(f"\n[{section}]")
        for f in fields(cls):
            md = f.metadata
            default = f.default if f.default is not MISSING else None
            flag = "--" + f.name.replace("_", "-")
            edge = edge_unit(f.name, md.get("unit", ""))
            if edge:
                flag += f", --{edge[0].replace('_', '-')} [{edge[1]}]"
            lines.append(f"  {flag}")
            lines.append(f"      {md.get('help', '')} [{md.get('unit', '-')}] (default {default})")
    return "\n".join(lines)


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--preset``, ``--config``, ``--set``, ``--help-config`` and one flag per config field.

    The ~60 field flags are accepted but listed only by ``--help-config`` (each command's help
    stays short).
    """
    g = parser.add_argument_group("robot and simulation config")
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
    g.add_argument(
        "--help-config",
        action=_HelpConfig,
        help="list the config flags (one per config field, SI or kPa/deg) and exit",
    )
    for section, cls in SECTIONS.items():
        for f in fields(cls):
            md = f.metadata
            default = f.default if f.default is not MISSING else None
            kind = type(default)
            parse = _bool if kind is bool else (str if kind in (str, tuple) else _number(kind))
            g.add_argument(
                "--" + f.name.replace("_", "-"),
                dest=f"cfg__{section}__{f.name}",
                type=parse,
                default=None,
                help=argparse.SUPPRESS,
            )
            edge = edge_unit(f.name, md.get("unit", ""))
            if edge:
                g.add_argument(
                    "--" + edge[0].replace("_", "-"),
                    dest=f"cfgx__{section}__{f.name}__{edge[0]}",
                    type=_number(float),
                    default=None,
                    help=argparse.SUPPRESS,
                )


def config_from_args(args: argparse.Namespace) -> TwinConfig:
    """The config the flags describe (raises ConfigError with a one-line message)."""
    cfg = preset(args.preset)
    if args.config:
        try:
            cfg = load_config(args.config, base=cfg)
        except (OSError, UnicodeDecodeError) as exc:
            what = "is not a text file" if isinstance(exc, UnicodeDecodeError) else exc.strerror
            raise ConfigError(f"--config {args.config!r}: {what}; allowed: a TOML file") from None
    overrides: dict[str, Any] = {}
    given: dict[str, str] = {}  # config key -> the flag that set it
    for item in args.set:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}; allowed: KEY=VALUE, e.g. body.length_m=0.12")
        key, text = item.split("=", 1)
        overrides[key.strip()] = parse_value(text.strip())
    for dest, value in sorted(vars(args).items()):
        if value is None or not dest.startswith(("cfg__", "cfgx__")):
            continue
        parts = dest.split("__")
        section, name = parts[1], parts[2]
        key = f"{section}.{name}"
        if dest.startswith("cfg__"):
            flag = "--" + name.replace("_", "-")
            overrides[key] = value
        else:
            edge = edge_unit(name, all_keys()[name][1].metadata.get("unit", ""))
            assert edge is not None
            flag = "--" + edge[0].replace("_", "-")
            overrides[key] = value * edge[2]
        if key in given:
            raise ConfigError(
                f"{given[key]} and {flag} both given ({key}); allowed: one of the two"
            )
        given[key] = flag
    return cfg.with_overrides(overrides) if overrides else cfg


def parse_value(text: str) -> Any:
    """A ``--set``/TOML-like scalar from text: bool, int, float, else the (unquoted) string."""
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
