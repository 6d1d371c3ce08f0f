"""Config fields with their unit, help, allowed range and source, and their validation.

``quantity(default, unit, help, ge=/gt=/le=/lt=, source=)`` declares a dataclass field whose
``metadata`` carries what the CLI turns into a ``--flag`` and the asset README into its table;
``validate_fields(section, obj)`` checks every field of a section against its range (one-line
``ConfigError``). Standard library only; ``twin.physics.sections`` declares the sections with it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import field, fields
from typing import Any


class ConfigError(ValueError):
    """A configuration value outside its allowed range, or an unknown key (one-line message).

    ``keys``: the config keys (``"section.name"``) the refused value depends on, so that the CLI
    can name what the user typed that set them (a flag, a ``--set``, a TOML line).
    """

    def __init__(self, message: str, keys: tuple[str, ...] | list[str] = ()) -> None:
        super().__init__(message)
        self.keys = tuple(keys)


def quantity(
    default: float | int | bool | str | tuple[float, ...],
    unit: str,
    help: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[Any, ...] | None = None,
    source: str = "",
) -> Any:
    return field(
        default=default,
        metadata={
            "unit": unit,
            "help": help,
            "gt": gt,
            "ge": ge,
            "lt": lt,
            "le": le,
            "choices": choices,
            "source": source,
        },
    )


def range_text(md: dict[str, Any]) -> str:
    if md.get("choices"):
        return "one of " + ", ".join(repr(c) for c in md["choices"])
    lo = f"> {md['gt']:g}" if md.get("gt") is not None else ""
    lo = lo or (f">= {md['ge']:g}" if md.get("ge") is not None else "")
    hi = f"< {md['lt']:g}" if md.get("lt") is not None else ""
    hi = hi or (f"<= {md['le']:g}" if md.get("le") is not None else "")
    return " and ".join(x for x in (lo, hi) if x) or "any finite value"


def validate_fields(section: str, obj: Any) -> None:
    for f in fields(obj):
        md = f.metadata
        v = getattr(obj, f.name)
        name = f"{section}.{f.name}"
        unit = f" {md['unit']}" if md.get("unit") and md["unit"] != "-" else ""
        if md.get("choices"):
            if v not in md["choices"]:
                raise ConfigError(f"{name} = {v!r}; allowed: {range_text(md)}", (name,))
            continue
        if isinstance(f.default, tuple):
            validate_tuple(name, obj, f, v, unit)
            continue
        if isinstance(f.default, bool):
            if not isinstance(v, bool):
                raise ConfigError(f"{name} = {v!r}; allowed: true or false", (name,))
            continue
        if isinstance(f.default, int) and not isinstance(f.default, bool):
            if isinstance(v, bool) or not isinstance(v, int):
                if isinstance(v, float) and v.is_integer():
                    v = int(v)
                    object.__setattr__(obj, f.name, v)
                else:
                    raise ConfigError(
                        f"{name} = {v!r}; allowed: an integer {range_text(md)}", (name,)
                    )
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ConfigError(f"{name} = {v!r}; allowed: a number {range_text(md)}{unit}", (name,))
        if not math.isfinite(v):
            raise ConfigError(f"{name} = {v!r}{unit}; allowed: finite, {range_text(md)}", (name,))
        ok = (
            (md.get("gt") is None or v > md["gt"])
            and (md.get("ge") is None or v >= md["ge"])
            and (md.get("lt") is None or v < md["lt"])
            and (md.get("le") is None or v <= md["le"])
        )
        if not ok:
            raise ConfigError(f"{name} = {v:g}{unit}; allowed: {range_text(md)}{unit}", (name,))


def validate_tuple(name: str, obj: Any, f: dataclasses.Field, v: Any, unit: str) -> None:
    """A fixed-length tuple of numbers, each within the field's range (lists accepted)."""
    md, n = f.metadata, len(f.default)
    if isinstance(v, str):
        try:
            v = tuple(float(x) for x in v.split(","))
        except ValueError:
            v = None
    ok = isinstance(v, list | tuple) and len(v) == n
    ok = ok and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
    if not ok:
        raise ConfigError(f"{name} = {v!r}; allowed: {n} numbers {range_text(md)}{unit}", (name,))
    v = tuple(float(x) for x in v)
    object.__setattr__(obj, f.name, v)
    for i, x in enumerate(v):
        inside = (
            math.isfinite(x)
            and (md.get("gt") is None or x > md["gt"])
            and (md.get("ge") is None or x >= md["ge"])
            and (md.get("lt") is None or x < md["lt"])
            and (md.get("le") is None or x <= md["le"])
        )
        if not inside:
            raise ConfigError(
                f"{name}[{i}] = {x:g}{unit}; allowed: {range_text(md)}{unit}", (name,)
            )
