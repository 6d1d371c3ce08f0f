"""The one typed configuration of the twin: every number a user may change, with its unit.

Field names end in their SI unit (``_m``, ``_pa``, ``_s``, ...); values inside are SI. Each field's
``metadata`` holds its unit, a help text, the allowed range and the source of its default, which the
CLI turns into ``--flag`` options and the asset README into its parameter table.

Presets are named (``PRESETS``); a TOML file (``--config robot.toml``) has one table per section::

    [body]
    length_m = 0.12
    [pneumatics]
    supply_pressure_pa = 60e3
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from twin.physics.fields import ConfigError
from twin.physics.modes import buckling_factor, fastest_mode_hz, mode_frequencies_hz
from twin.physics.properties import BodyProperties
from twin.physics.sections import (
    ASSUMED,
    ECOFLEX,
    BodyConfig,
    ExperimentConfig,
    PneumaticsConfig,
    SensorConfig,
    SimConfig,
)
from twin.plant import MAX_SAMPLES

__all__ = [
    "ASSUMED",
    "ECOFLEX",
    "MAX_SAMPLES",
    "PRESETS",
    "SECTIONS",
    "BodyConfig",
    "ConfigError",
    "ExperimentConfig",
    "PneumaticsConfig",
    "SensorConfig",
    "SimConfig",
    "TwinConfig",
    "load_config",
    "preset",
    "read_toml",
    "resolve_key",
    "stable_step_limit_s",
]


# Largest stable step times omega_max, for each integrator with explicit joint stiffness (MuJoCo's
# Euler, implicit and implicitfast treat damping implicitly but stiffness explicitly: semi-implicit
# Euler, stable for omega h < 2; RK4 reaches 2 sqrt(2) on the imaginary axis). The margin keeps
# the step 20% below the limit measured with zero damping (scripts/stability_limit.py).
_STABLE_OMEGA_H = {"implicitfast": 2.0, "implicit": 2.0, "Euler": 2.0, "RK4": 2.0 * math.sqrt(2)}
STABILITY_MARGIN = 0.8
# the body keys a derived limit (stable step, buckling, held bend) depends on
STIFFNESS_KEYS = tuple(
    "body." + k
    for k in (
        "length_m",
        "outer_diameter_m",
        "chamber_diameter_m",
        "chamber_radius_m",
        "youngs_modulus_pa",
        "density_kg_m3",
        "plate_mass_kg",
        "plate_thickness_m",
        "n_segments",
        "shear",
        "poisson_ratio",
        "shear_coefficient",
        "wall_stiffness_deviation",
        "chamber_area_deviation",
        "chamber_radius_deviation",
    )
)


def stable_step_limit_s(body: BodyConfig, integrator: str) -> float:
    """The largest physics step [s] the config accepts for ``body`` with ``integrator``.

    RK4 integrates the damping explicitly too, so its limit comes from every mode's damped
    eigenvalues lambda = -beta w^2 / 2 +- sqrt((beta w^2 / 2)^2 - w^2) (joint damping beta k
    makes the modes of K v = w^2 M v decouple): the largest h with h lambda inside RK4's region
    |1 + z + z^2/2 + z^3/6 + z^4/24| <= 1 for all of them, found by bisection.
    """
    omega = 2 * math.pi * fastest_mode_hz(body)
    if integrator != "RK4":
        return STABILITY_MARGIN * _STABLE_OMEGA_H[integrator] / omega
    return STABILITY_MARGIN * _rk4_limit_s(body)


def _limit_rule(integrator: str) -> str:
    if integrator == "RK4":
        return "RK4's region with the damping explicit"
    return f"stable below {_STABLE_OMEGA_H[integrator]:.3g}/omega"


def _rk4_limit_s(body: BodyConfig) -> float:
    beta = body.damping_beta_s
    limit = math.inf
    for f in mode_frequencies_hz(body):
        w = 2 * math.pi * f
        half = beta * w * w / 2
        root = complex(half * half - w * w) ** 0.5
        for lam in (-half + root, -half - root):
            lo, hi = 0.0, 3.0 / abs(lam)  # RK4's region lies within |z| < 3
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if _rk4_growth(mid * lam) <= 1.0 else (lo, mid)
            limit = min(limit, lo)
    return limit


def _rk4_growth(z: complex) -> float:
    """|R(z)| of RK4's stability function R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24."""
    return abs(1 + z + z * z / 2 + z**3 / 6 + z**4 / 24)


SECTIONS: dict[str, type] = {
    "body": BodyConfig,
    "pneumatics": PneumaticsConfig,
    "sensor": SensorConfig,
    "sim": SimConfig,
    "experiment": ExperimentConfig,
}


@dataclass(frozen=True)
class TwinConfig:
    """Everything the twin needs, by section."""

    name: str = "paper"
    body: BodyConfig = field(default_factory=BodyConfig)
    pneumatics: PneumaticsConfig = field(default_factory=PneumaticsConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)

    def __post_init__(self) -> None:
        sim = self.sim
        try:
            limit = stable_step_limit_s(self.body, sim.integrator)
        except np.linalg.LinAlgError:  # the chain's mass matrix is singular to the last bit
            raise ConfigError(
                f"body: the chain's mass matrix is singular (body.length_m ="
                f" {self.body.length_m:g} m, body.outer_diameter_m ="
                f" {self.body.outer_diameter_m:g} m); allowed: a body whose segments have mass",
                STIFFNESS_KEYS,
            ) from None
        if sim.physics_dt_s > limit:
            raise ConfigError(
                f"sim.physics_dt_s = {sim.physics_dt_s:g} s; allowed: <= {limit:.3g} s for"
                f" {self.body.n_segments} segments with {sim.integrator}"
                f" (fastest mode {fastest_mode_hz(self.body):.0f} Hz,"
                f" {_limit_rule(sim.integrator)}, {STABILITY_MARGIN:g} of that allowed;"
                # every mode's omega grows as sqrt(E): the modulus this step still takes
                f" or body.youngs_modulus_pa <="
                f" {self.body.youngs_modulus_pa * (limit / sim.physics_dt_s) ** 2:.3g} Pa)",
                ("sim.physics_dt_s", "sim.integrator", *STIFFNESS_KEYS, "body.damping_beta_s"),
            )
        ratio = sim.control_period_s / sim.physics_dt_s
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ConfigError(
                f"sim.control_period_s = {sim.control_period_s:g} s is not an integer multiple of"
                f" sim.physics_dt_s = {sim.physics_dt_s:g} s (ratio {ratio:.6g}); allowed: an"
                " integer multiple (refused rather than rounded)",
                ("sim.control_period_s", "sim.physics_dt_s"),
            )
        checks = (
            (
                "sensor.latency_s",
                self.sensor.latency_s,
                "sim.physics_dt_s",
                sim.physics_dt_s,
            ),
        )
        for name, value, of_name, of in checks:
            r = value / of
            if abs(r - round(r)) > 1e-9 * max(r, 1.0):
                raise ConfigError(
                    f"{name} = {value:g} s is not an integer multiple of {of_name} = {of:g} s;"
                    " allowed: an integer multiple",
                    (name, of_name),
                )

        ex = self.experiment
        if ex.actuation_pressure_pa > self.pneumatics.supply_pressure_pa:
            raise ConfigError(
                f"experiment.actuation_pressure_pa = {ex.actuation_pressure_pa:g} Pa; allowed:"
                f" <= pneumatics.supply_pressure_pa = {self.pneumatics.supply_pressure_pa:g} Pa",
                ("experiment.actuation_pressure_pa", "pneumatics.supply_pressure_pa"),
            )
        run_s = ex.settle_s + ex.pre_release_s + ex.duration_s
        if run_s / sim.control_period_s > MAX_SAMPLES:
            raise ConfigError(
                f"experiment settle_s + pre_release_s + duration_s = {run_s:g} s is"
                f" {run_s / sim.control_period_s:.3g} samples; allowed: at most {MAX_SAMPLES:.0e}"
                f" samples ({MAX_SAMPLES * sim.control_period_s:g} s at Ts ="
                f" {sim.control_period_s:g} s)",
                (
                    "experiment.settle_s",
                    "experiment.pre_release_s",
                    "experiment.duration_s",
                    "sim.control_period_s",
                ),
            )
        self._check_stands()

    def _check_stands(self) -> None:
        """Refuse a body that cannot stand under its own weight or bends past 90 deg held."""
        b = self.body
        if self.sim.gravity:
            margin = buckling_factor(b)
            if not margin > 1.0:
                raise ConfigError(
                    f"the body buckles under its own weight: buckling margin {margin:.3g} (the"
                    f" factor on gravity at which it buckles) with body.length_m = {b.length_m:g}"
                    f" m, outer_diameter_m = {b.outer_diameter_m:g} m, youngs_modulus_pa ="
                    f" {b.youngs_modulus_pa:g} Pa, density_kg_m3 = {b.density_kg_m3:g},"
                    f" plate_mass_kg = {b.plate_mass_kg:g} kg; allowed: a margin > 1 (a"
                    " stiffer, shorter, thicker or lighter body, or sim.gravity = false)",
                    (*STIFFNESS_KEYS, "sim.gravity"),
                )
        # pure-moment elastica: tip angle M L / EI exactly; gravity only bends it further
        p_act = self.experiment.actuation_pressure_pa
        bend = BodyProperties.of(b).bend_per_pa_rad * p_act
        if bend >= math.pi / 2:
            raise ConfigError(
                f"experiment.actuation_pressure_pa = {p_act:g} Pa bends the body"
                f" {math.degrees(bend):.0f} deg (M L / EI with body.youngs_modulus_pa ="
                f" {b.youngs_modulus_pa:g} Pa, length_m = {b.length_m:g} m); allowed: a held bend"
                f" below 90 deg (actuation_pressure_pa < {p_act * (math.pi / 2) / bend:.3g} Pa"
                " or a stiffer body)",
                ("experiment.actuation_pressure_pa", *STIFFNESS_KEYS),
            )

    @property
    def steps_per_control(self) -> int:
        return round(self.sim.control_period_s / self.sim.physics_dt_s)

    def with_overrides(self, overrides: dict[str, Any]) -> TwinConfig:
        """A copy with ``{"section.key": value}`` or ``{"key": value}`` (unique key) replaced."""
        changes: dict[str, dict[str, Any]] = {}
        for key, value in overrides.items():
            section, name = resolve_key(key)
            changes.setdefault(section, {})[name] = value
        kwargs: dict[str, Any] = {}
        for section, ch in changes.items():
            try:
                kwargs[section] = replace(getattr(self, section), **ch)
            except TypeError as exc:  # pragma: no cover - resolve_key guards names
                raise ConfigError(str(exc)) from None
        return replace(self, **kwargs)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name} | {s: dataclasses.asdict(getattr(self, s)) for s in SECTIONS}

    def to_toml(self) -> str:
        """TOML text that ``load_config`` reads back to an equal config."""
        lines = [f'name = "{self.name}"', ""]
        for s in SECTIONS:
            lines.append(f"[{s}]")
            sec = getattr(self, s)
            for f in fields(sec):
                v = getattr(sec, f.name)
                unit = f.metadata.get("unit", "")
                if isinstance(v, bool):
                    text = "true" if v else "false"
                elif isinstance(v, str):
                    text = f'"{v}"'
                elif isinstance(v, tuple):
                    text = "[" + ", ".join(repr(x) for x in v) + "]"
                else:
                    text = repr(v)
                lines.append(f"{f.name} = {text}  # [{unit}] {f.metadata.get('help', '')}")
            lines.append("")
        return "\n".join(lines)


def all_keys() -> dict[str, tuple[str, dataclasses.Field]]:
    """Field name -> (section, field) for every config field."""
    out: dict[str, tuple[str, dataclasses.Field]] = {}
    for s, cls in SECTIONS.items():
        for f in fields(cls):
            out[f.name] = (s, f)
    return out


REMOVED_KEYS = {
    "pneumatic_step_s": "the gas model advances with the body at sim.physics_dt_s",
    "coupling_step_s": "chamber forces are updated every physics step (sim.physics_dt_s)",
}


def resolve_key(key: str) -> tuple[str, str]:
    """``"body.length_m"`` or ``"length_m"`` -> ``("body", "length_m")``."""
    gone = REMOVED_KEYS.get(key.rsplit(".", 1)[-1])
    if gone is not None:
        raise ConfigError(f"config key {key!r} was removed: {gone}; delete it")
    if "." in key:
        section, name = key.split(".", 1)
        if section not in SECTIONS:
            raise ConfigError(f"unknown config section {section!r}; allowed: {', '.join(SECTIONS)}")
        if name not in {f.name for f in fields(SECTIONS[section])}:
            allowed = ", ".join(f.name for f in fields(SECTIONS[section]))
            raise ConfigError(f"unknown config key {key!r}; allowed in [{section}]: {allowed}")
        return section, name
    keys = all_keys()
    if key not in keys:
        raise ConfigError(f"unknown config key {key!r}; see `twin model --help` for the keys")
    return keys[key][0], key


def read_toml(path: str | Path) -> tuple[str | None, dict[str, Any]]:
    """(name or None, ``{"section.key": value}``) of a TOML config file, keys not yet checked."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file {str(path)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {str(path)!r} is not valid TOML: {exc}") from None
    name = data.pop("name", None)
    if name is not None and not isinstance(name, str):
        raise ConfigError(f"{str(path)!r}: name = {name!r}; allowed: a string")
    overrides: dict[str, Any] = {}
    for section, table in data.items():
        if section not in SECTIONS or not isinstance(table, dict):
            raise ConfigError(
                f"unknown config section {section!r} in {str(path)!r};"
                f" allowed: {', '.join(SECTIONS)}"
            )
        for k, v in table.items():
            overrides[f"{section}.{k}"] = v
    return name, overrides


def load_config(path: str | Path, base: TwinConfig | None = None) -> TwinConfig:
    """Read a TOML file of ``[section]`` tables over ``base`` (default: the paper preset)."""
    cfg = base or preset("paper")
    name, overrides = read_toml(path)
    return replace(cfg.with_overrides(overrides), name=name or cfg.name)


PRESETS: dict[str, TwinConfig] = {
    "paper": TwinConfig(),
    "paper-shear": TwinConfig(name="paper-shear", body=BodyConfig(shear=True)),
    "bluetooth": TwinConfig(
        name="bluetooth",
        sensor=SensorConfig(
            noise_std_rad=math.radians(0.2), latency_s=0.015, drop_probability=0.02
        ),
    ),
}


def preset(name: str) -> TwinConfig:
    """A named preset (``paper``, ``paper-shear``, ``bluetooth``)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"preset = {name!r}; allowed: {', '.join(PRESETS)}") from None
