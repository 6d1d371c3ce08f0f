"""Plant perturbations: ``--perturb section.key=+-X%`` or ``section.key=VALUE`` for any config key.

A perturbation changes only the plant a controller runs on; the design twin stays nominal.

- ``section.key=-20%`` (or ``key=+5%``, a unique field name is enough): relative, the nominal
  value times (1 + X / 100); only for numeric fields;
- ``section.key=VALUE``: absolute, in the field's SI unit (what the config and ``--set`` use);
- the short names of earlier releases stay as aliases: ``youngs_modulus``, ``damping``,
  ``plate_mass``, ``conductances`` (both valve conductances), ``supply``, ``valve_delay``.

Several perturbations of different keys combine in one run; the same key twice is refused.
The result is checked against the config's ranges (a ``ConfigError`` names the key, its value
and the allowed range). Standard library only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from twin.physics.config import ConfigError, TwinConfig, resolve_key

ALIASES: dict[str, tuple[str, ...]] = {
    "youngs_modulus": ("body.youngs_modulus_pa",),
    "damping": ("body.damping_beta_s",),
    "plate_mass": ("body.plate_mass_kg",),
    "conductances": (
        "pneumatics.inflate_conductance_m3_s_pa",
        "pneumatics.exhaust_conductance_m3_s_pa",
    ),
    "supply": ("pneumatics.supply_pressure_pa",),
    "valve_delay": ("pneumatics.valve_delay_s",),
}
SYNTAX = "SECTION.KEY=+-X% or SECTION.KEY=VALUE (SI), or an alias: " + ", ".join(ALIASES)


@dataclass(frozen=True)
class Perturbation:
    """One change of the plant: ``key`` ("section.name"), ``value``, relative or absolute."""

    key: str
    value: float
    relative: bool  # True: new = old * (1 + value); False: new = value [SI]

    def describe(self) -> str:
        value = f"{self.value * 100:+g}%" if self.relative else f"{self.value:g}"
        return f"{self.key}={value}"


def parse_perturbation(text: str) -> list[Perturbation]:
    """``"body.youngs_modulus_pa=-20%"`` -> perturbations (an alias may name several keys).

    Raises ``ConfigError`` (one line) for a bad syntax, an unknown key or a non-numeric value.
    """
    name, sep, raw = text.partition("=")
    name, raw = name.strip(), raw.strip()
    if not sep or not name or not raw:
        raise ConfigError(f"--perturb {text!r}; allowed: {SYNTAX}")
    alias = name.replace("-", "_")
    if alias in ALIASES:
        keys = ALIASES[alias]
    else:
        try:
            section, field = resolve_key(name)
        except ConfigError as exc:
            raise ConfigError(
                f"--perturb {text!r}: {exc}; allowed: section.key or {', '.join(sorted(ALIASES))}"
            ) from None
        keys = (f"{section}.{field}",)
    relative = raw.endswith("%")
    number = raw[:-1].strip() if relative else raw
    try:
        value = float(number)
    except ValueError:
        raise ConfigError(
            f"--perturb {text!r}: {number!r} is not a number; allowed: {SYNTAX}"
        ) from None
    if not math.isfinite(value):
        raise ConfigError(f"--perturb {text!r}: {value!r}; allowed: a finite number")
    if relative:
        value /= 100.0
        if value <= -1.0:
            raise ConfigError(f"--perturb {text!r} = {value * 100:g}%; allowed: > -100%")
    return [Perturbation(k, value, relative) for k in keys]


def parse_all(texts: list[str] | None) -> list[Perturbation]:
    """Every ``--perturb`` argument, in order; a key perturbed twice is an error naming both
    (two changes of one key would compound, -20 % then +20 % giving -4 %, not what was meant)."""
    out: list[Perturbation] = []
    by_key: dict[str, str] = {}
    for t in texts or []:
        for p in parse_perturbation(t):
            if p.key in by_key:
                raise ConfigError(
                    f"--perturb {by_key[p.key]} and --perturb {t} both change {p.key};"
                    " allowed: one perturbation per key"
                )
            by_key[p.key] = t
            out.append(p)
    return out


def perturbed(cfg: TwinConfig, perturbations: list[Perturbation]) -> TwinConfig:
    """``cfg`` with each perturbation applied in order (ConfigError when out of range)."""
    for p in perturbations:
        section, name = p.key.split(".", 1)
        old = getattr(getattr(cfg, section), name)
        if p.relative:
            if isinstance(old, bool) or not isinstance(old, int | float):
                raise ConfigError(
                    f"--perturb {p.describe()}: {p.key} = {old!r} is not numeric; allowed: a"
                    " relative change of a numeric key"
                )
            new: float | int = old * (1.0 + p.value)
            if isinstance(old, int):
                new = round(new)
        else:
            new = int(p.value) if isinstance(old, int) and p.value.is_integer() else p.value
        try:
            cfg = cfg.with_overrides({p.key: new})
        except ConfigError as exc:
            raise ConfigError(f"--perturb {p.describe()}: {exc}") from None
    return cfg


def describe_all(perturbations: list[Perturbation]) -> dict[str, str]:
    """``{"key": "+20%" or "value"}`` for run metadata (JSON)."""
    return {
        p.key: (f"{p.value * 100:+g}%" if p.relative else f"{p.value:g}") for p in perturbations
    }
