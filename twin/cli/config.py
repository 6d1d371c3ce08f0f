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
from dataclasses import MISSING, dataclass, fields, replace
from typing import Any

from twin.physics.config import (
    PRESETS,
    SECTIONS,
    ConfigError,
    TwinConfig,
    all_keys,
    preset,
    read_toml,
    resolve_key,
)


def _bool(text: str) -> bool:
    t = text.strip().lower()
    if t in ("1", "true", "yes", "on"):
        return True
    if t in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"{text!r} is not a boolean; allowed: true or false")


class _TypedFloat(float):
    """A float that remembers the text it was parsed from (error messages quote the user)."""

    text: str


class _TypedInt(int):
    text: str


def _number(kind: type):
    def parse(text: str) -> Any:
        try:
            value = _TypedInt(text) if kind is int else _TypedFloat(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'an integer' if kind is int else 'a number'}"
            ) from None
        value.text = text
        return value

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


@dataclass(frozen=True)
class Input:
    """One thing the user typed that sets a config key."""

    key: str  # "section.name"
    value: Any  # SI
    text: str  # as typed: "--youngs-modulus-kpa 69", "--set body.length_m=0.12", "f.toml: ..."


def config_inputs(args: argparse.Namespace) -> tuple[TwinConfig, str | None, list[Input]]:
    """(preset, TOML name, every input that sets a key), each key once.

    Precedence, lowest first: ``--preset``, then ``--config FILE.toml``, then the command line
    (``--set`` and the per-field flags, equal rank). A key set twice on the command line (a flag
    and a ``--set``, two ``--set``, a field's SI and kPa/deg flags) is an error naming both,
    whatever the values: nothing the user typed is dropped.
    """
    cfg = preset(args.preset)
    inputs: dict[str, Input] = {}
    name = None
    if args.config:
        try:
            name, file_values = read_toml(args.config)
        except (OSError, UnicodeDecodeError) as exc:
            what = "is not a text file" if isinstance(exc, UnicodeDecodeError) else exc.strerror
            raise ConfigError(f"--config {args.config!r}: {what}; allowed: a TOML file") from None
        for key, value in file_values.items():
            section, field_name = resolve_key(key)
            full = f"{section}.{field_name}"
            inputs[full] = Input(
                full, value, f"{args.config}: [{section}] {field_name} = {value!r}"
            )
    from_command_line: dict[str, Input] = {}

    def add(key: str, value: Any, text: str) -> None:
        section, field_name = resolve_key(key)
        full = f"{section}.{field_name}"
        if full in from_command_line:
            raise ConfigError(
                f"{from_command_line[full].text} and {text} both given (each sets {full});"
                " allowed: one of them"
            )
        from_command_line[full] = Input(full, value, text)

    for item in args.set:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}; allowed: KEY=VALUE, e.g. body.length_m=0.12")
        key, text = item.split("=", 1)
        try:
            add(key.strip(), parse_value(text.strip()), f"--set {item}")
        except ConfigError as exc:
            if str(exc).startswith("--set"):
                raise
            raise ConfigError(f"--set {item}: {exc}", exc.keys) from None
    for dest, value in sorted(vars(args).items()):
        if value is None or not dest.startswith(("cfg__", "cfgx__")):
            continue
        parts = dest.split("__")
        section, field_name = parts[1], parts[2]
        if dest.startswith("cfg__"):
            flag = "--" + field_name.replace("_", "-")
            si = float(value) if isinstance(value, float) else value
            si = int(si) if isinstance(si, int) and not isinstance(si, bool) else si
        else:
            edge = edge_unit(field_name, all_keys()[field_name][1].metadata.get("unit", ""))
            assert edge is not None
            flag = "--" + edge[0].replace("_", "-")
            si = float(value) * edge[2] if math.isfinite(value) else float(value)
        add(f"{section}.{field_name}", si, f"{flag} {_typed(value)}")
    inputs.update(from_command_line)
    return cfg, name, list(inputs.values())


def _typed(value: Any) -> str:
    if hasattr(value, "text"):
        return value.text
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def config_from_args(args: argparse.Namespace) -> TwinConfig:
    """The config the flags describe (raises ConfigError with a one-line message).

    A refused value is reported with what the user typed that set it (or the inputs a derived
    limit depends on), then the config's own message.
    """
    cfg, name, inputs = config_inputs(args)
    try:
        out = cfg.with_overrides({i.key: i.value for i in inputs}) if inputs else cfg
    except ConfigError as exc:
        raise ConfigError(name_inputs(exc, inputs), exc.keys) from None
    except (OverflowError, ZeroDivisionError) as exc:  # pragma: no cover - bounds prevent these
        typed = "; ".join(i.text for i in inputs)
        raise ConfigError(f"{typed}: out of range ({exc})") from None
    return replace(out, name=name) if name else out


def name_inputs(exc: ConfigError, inputs: list[Input]) -> str:
    """``exc``'s message after the inputs among its keys the user typed (none: unchanged)."""
    keys = set(exc.keys)
    typed = [i.text for i in inputs if i.key in keys]
    return f"{'; '.join(typed)}: {exc}" if typed else str(exc)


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
