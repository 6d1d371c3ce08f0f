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


class ConfigError(ValueError):
    """A configuration value outside its allowed range, or an unknown key (one-line message)."""


def _f(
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


def _range_text(md: dict[str, Any]) -> str:
    if md.get("choices"):
        return "one of " + ", ".join(repr(c) for c in md["choices"])
    lo = f"> {md['gt']:g}" if md.get("gt") is not None else ""
    lo = lo or (f">= {md['ge']:g}" if md.get("ge") is not None else "")
    hi = f"< {md['lt']:g}" if md.get("lt") is not None else ""
    hi = hi or (f"<= {md['le']:g}" if md.get("le") is not None else "")
    return " and ".join(x for x in (lo, hi) if x) or "any finite value"


def _validate_fields(section: str, obj: Any) -> None:
    for f in fields(obj):
        md = f.metadata
        v = getattr(obj, f.name)
        name = f"{section}.{f.name}"
        unit = f" {md['unit']}" if md.get("unit") and md["unit"] != "-" else ""
        if md.get("choices"):
            if v not in md["choices"]:
                raise ConfigError(f"{name} = {v!r}; allowed: {_range_text(md)}")
            continue
        if isinstance(f.default, tuple):
            _validate_tuple(name, obj, f, v, unit)
            continue
        if isinstance(f.default, bool):
            if not isinstance(v, bool):
                raise ConfigError(f"{name} = {v!r}; allowed: true or false")
            continue
        if isinstance(f.default, int) and not isinstance(f.default, bool):
            if isinstance(v, bool) or not isinstance(v, int):
                if isinstance(v, float) and v.is_integer():
                    v = int(v)
                    object.__setattr__(obj, f.name, v)
                else:
                    raise ConfigError(f"{name} = {v!r}; allowed: an integer {_range_text(md)}")
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ConfigError(f"{name} = {v!r}; allowed: a number {_range_text(md)}{unit}")
        if not math.isfinite(v):
            raise ConfigError(f"{name} = {v!r}{unit}; allowed: finite, {_range_text(md)}")
        ok = (
            (md.get("gt") is None or v > md["gt"])
            and (md.get("ge") is None or v >= md["ge"])
            and (md.get("lt") is None or v < md["lt"])
            and (md.get("le") is None or v <= md["le"])
        )
        if not ok:
            raise ConfigError(f"{name} = {v:g}{unit}; allowed: {_range_text(md)}{unit}")


def _validate_tuple(name: str, obj: Any, f: dataclasses.Field, v: Any, unit: str) -> None:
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
        raise ConfigError(f"{name} = {v!r}; allowed: {n} numbers {_range_text(md)}{unit}")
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
            raise ConfigError(f"{name}[{i}] = {x:g}{unit}; allowed: {_range_text(md)}{unit}")


ECOFLEX = "Smooth-On Ecoflex 00-30 technical bulletin"
ASSUMED = "assumption: the paper gives no dimensions"


@dataclass(frozen=True)
class BodyConfig:
    """Geometry, material and damping of the silicone body and its top plate."""

    length_m: float = _f(
        0.100, "m", "free length of the body above the clamp", gt=0, source=ASSUMED
    )
    outer_diameter_m: float = _f(0.035, "m", "outer diameter of the cylinder", gt=0, source=ASSUMED)
    chamber_diameter_m: float = _f(0.008, "m", "diameter of each chamber", gt=0, source=ASSUMED)
    chamber_radius_m: float = _f(
        0.011, "m", "radial position of the chamber centres", gt=0, source=ASSUMED
    )
    youngs_modulus_pa: float = _f(
        69e3,
        "Pa",
        "Young's modulus of the silicone",
        gt=0,
        source=ECOFLEX + ": 100% modulus 10 psi",
    )
    poisson_ratio: float = _f(
        0.49,
        "-",
        "Poisson's ratio (shear modulus G = E / (2 (1 + nu)))",
        ge=0,
        lt=0.5,
        source="nearly incompressible elastomer",
    )
    density_kg_m3: float = _f(
        1070.0,
        "kg/m^3",
        "density of the silicone",
        gt=0,
        source=ECOFLEX + ": specific gravity 1.07",
    )
    plate_mass_kg: float = _f(
        0.010,
        "kg",
        "mass of the top plate with the orientation sensor",
        ge=0,
        source="assumption: 3D-printed plate + IMU board",
    )
    plate_thickness_m: float = _f(0.004, "m", "thickness of the top plate", gt=0, source=ASSUMED)
    n_segments: int = _f(
        5,
        "-",
        "number of rigid segments (= nodes with a pair of bending hinges)",
        ge=2,
        le=200,
        source="convergence study: f1 +0.7% of the Rayleigh beam at 5 segments, +0.2% at 10;"
        " held bend at 35 kPa +0.6% of the elastica at 5, +0.16% at 10",
    )
    damping_beta_s: float = _f(
        0.022,
        "s",
        "stiffness-proportional (material) damping: joint damping = beta * EI / l",
        ge=0,
        le=1.0,
        source="calibrated to the paper's figure 1 (settling time)",
    )
    damping_quadratic: float = _f(
        0.0,
        "-",
        "quadratic damping per joint as a fraction of beta*k*|omega| (1/(rad/s))",
        ge=0,
        le=10,
        source="calibrated (second damping term; 0 = not needed)",
    )
    shear: bool = _f(
        False,
        "-",
        "add shear flexibility (Timoshenko) as slide joints per segment",
        source="option",
    )
    shear_coefficient: float = _f(
        0.89,
        "-",
        "Timoshenko shear coefficient kappa of the section",
        gt=0,
        le=1,
        source="solid circle 6(1+nu)/(7+6nu)",
    )
    chamber_area_deviation: tuple[float, ...] = _f(
        (0.0,) * 6,
        "-",
        "relative deviation of each chamber's area from nominal, chambers 0..5",
        ge=-0.5,
        le=0.5,
        source="manufacturing asymmetry; 0 = symmetric (a few % plausible for cast silicone)",
    )
    chamber_radius_deviation: tuple[float, ...] = _f(
        (0.0,) * 6,
        "-",
        "relative deviation of each chamber's radial position from nominal, chambers 0..5",
        ge=-0.2,
        le=0.2,
        source="manufacturing asymmetry (core pin offset); 0 = symmetric",
    )
    wall_stiffness_deviation: tuple[float, ...] = _f(
        (0.0,) * 6,
        "-",
        "relative deviation of the modulus of the 60-degree sector around each chamber",
        ge=-0.5,
        le=0.5,
        source="manufacturing asymmetry (uneven mixing or curing); 0 = symmetric",
    )

    def __post_init__(self) -> None:
        _validate_fields("body", self)
        r_out = self.outer_diameter_m / 2
        wall = r_out - (self.chamber_radius_m + self.chamber_diameter_m / 2)
        if wall <= 0:
            raise ConfigError(
                f"body.chamber_radius_m = {self.chamber_radius_m:g} m leaves no outer wall with"
                f" chamber_diameter_m = {self.chamber_diameter_m:g} m; allowed: chamber_radius_m <"
                f" {r_out - self.chamber_diameter_m / 2:g} m"
            )
        # adjacent chambers sit 60 deg apart: their centre distance equals the chamber radius
        if self.chamber_radius_m <= self.chamber_diameter_m:
            raise ConfigError(
                f"body.chamber_radius_m = {self.chamber_radius_m:g} m leaves no wall between"
                f" adjacent chambers of diameter {self.chamber_diameter_m:g} m; allowed:"
                f" chamber_radius_m > {self.chamber_diameter_m:g} m"
            )
        for i in range(6):
            d_i = self.chamber_diameter_m * math.sqrt(1.0 + self.chamber_area_deviation[i])
            r_i = self.chamber_radius_m * (1.0 + self.chamber_radius_deviation[i])
            # each hole must stay inside the body and inside its own 60-degree sector
            if r_i + d_i / 2 >= r_out or d_i >= r_i:
                raise ConfigError(
                    f"body.chamber_radius_deviation[{i}] = {self.chamber_radius_deviation[i]:g}"
                    f" with chamber_area_deviation[{i}] = {self.chamber_area_deviation[i]:g}"
                    f" puts chamber {i} (radius {r_i:g} m, diameter {d_i:g} m) through a wall;"
                    f" allowed: radius + diameter/2 < {r_out:g} m and diameter < radius"
                )

    @property
    def symmetric(self) -> bool:
        """No manufacturing deviation: the nominal six-fold symmetric section."""
        devs = (
            self.chamber_area_deviation
            + self.chamber_radius_deviation
            + self.wall_stiffness_deviation
        )
        return not any(devs)

    @property
    def shear_modulus_pa(self) -> float:
        return self.youngs_modulus_pa / (2.0 * (1.0 + self.poisson_ratio))


@dataclass(frozen=True)
class PneumaticsConfig:
    """Pump, 3/3 valves and chamber gas (ISO 6358 orifice flow)."""

    supply_pressure_pa: float = _f(
        40e3,
        "Pa",
        "pump supply gauge pressure",
        gt=0,
        source="assumption: 12 V mini diaphragm pump near its stall pressure",
    )
    atmosphere_pa: float = _f(
        101325.0, "Pa", "absolute atmospheric pressure", gt=0, source="standard atmosphere"
    )
    inflate_conductance_m3_s_pa: float = _f(
        4e-9,
        "m^3/(s Pa)",
        "ISO 6358 sonic conductance C of the inflate path (buffer tank, tube and valve)",
        gt=0,
        source="assumption: valve-limited path fed from a buffer tank the pump keeps charged,"
        " C = 0.4 dm^3/(s bar); a 0.5 L tank sags < 1 kPa per 35 kPa fill of a 10 mL chamber",
    )
    exhaust_conductance_m3_s_pa: float = _f(
        3e-9,
        "m^3/(s Pa)",
        "ISO 6358 sonic conductance C of the exhaust path",
        gt=0,
        source="assumption: miniature solenoid valve, C = 0.3 dm^3/(s bar)",
    )
    critical_pressure_ratio: float = _f(
        0.3, "-", "ISO 6358 critical pressure ratio b", gt=0, lt=1, source="typical small valve"
    )
    dead_volume_m3: float = _f(
        5e-6,
        "m^3",
        "tubing and fitting volume per chamber",
        ge=0,
        source="assumption: 0.4 m of 4 mm tube",
    )
    polytropic_index: float = _f(
        1.2,
        "-",
        "polytropic index n of the chamber gas",
        ge=1,
        le=1.4,
        source="between isothermal (1) and adiabatic (1.4)",
    )
    gas_temperature_k: float = _f(
        293.15, "K", "supply gas temperature", gt=0, source="ISO 6358 reference 20 degC"
    )
    valve_delay_s: float = _f(
        0.005,
        "s",
        "valve switching delay (dead time from command to flow)",
        ge=0,
        source="assumption: small solenoid valve (catalogue response times 5-10 ms); also the"
        " SMC's margin: with 2 ms the command's effect within its own period destabilises it",
    )
    wall_compliance_m3_pa: float = _f(
        0.0,
        "m^3/Pa",
        "chamber wall compliance dV/dp: gas volume grows by this times the gauge pressure",
        ge=0,
        source="assumption: 0 (the surrounding silicone carries the chamber; its deformation is"
        " the tendon elongation). A free thin-walled elastic tube (radius r, wall t, modulus E)"
        " would give dV/dp = 2 r V / (E t) from the hoop strain p r / (E t) (thin-walled"
        " pressure vessel, e.g. Timoshenko, Strength of Materials I, sec. 2.3)",
    )
    regulator_band_pa: float = _f(
        500.0,
        "Pa",
        "half-width of the pressure regulator's hold band (a sealed valve reopens outside it)",
        ge=0,
        source="assumption: about 1 % of the supply (0.5 deg of bend at the actuation gain)",
    )

    def __post_init__(self) -> None:
        _validate_fields("pneumatics", self)


@dataclass(frozen=True)
class SensorConfig:
    """Orientation sensor on the top plate and its Bluetooth link (all off by default)."""

    noise_std_rad: float = _f(0.0, "rad", "white noise on the bending angle", ge=0, source="off")
    bias_rad: float = _f(0.0, "rad", "constant bias on the bending angle", source="off")
    latency_s: float = _f(
        0.0,
        "s",
        "age of a sample when it is read (multiple of the physics step)",
        ge=0,
        le=1.0,
        source="off; HC-05 links add a few to 100+ ms",
    )
    drop_probability: float = _f(
        0.0, "-", "probability that a sample is missing (held)", ge=0, lt=1, source="off"
    )
    seed: int = _f(0, "-", "seed of the sensor noise and drop generator", ge=0, source="-")

    def __post_init__(self) -> None:
        _validate_fields("sensor", self)


@dataclass(frozen=True)
class SimConfig:
    """Time steps and the world."""

    physics_dt_s: float = _f(
        0.001,
        "s",
        "MuJoCo time step",
        gt=0,
        le=0.01,
        source="notes: stable and energy-consistent at 1 ms; refused above 0.8 of the stability"
        " limit of the fastest mode (2.6 ms at 5 segments, 1.06 ms at 10, 0.51 ms at 20)",
    )
    control_period_s: float = _f(
        0.02,
        "s",
        "control period Ts (integer multiple of the physics step)",
        gt=0,
        source="paper: Ts = 0.02 s",
    )
    gravity: bool = _f(True, "-", "gravity on (the body stands upright)", source="the rig")
    integrator: str = _f(
        "implicitfast",
        "-",
        "MuJoCo integrator",
        choices=("implicitfast", "implicit", "RK4", "Euler"),
        source="-",
    )

    def __post_init__(self) -> None:
        _validate_fields("sim", self)


@dataclass(frozen=True)
class ExperimentConfig:
    """The default deactuation experiment."""

    chamber: int = _f(0, "-", "chamber held and then released", ge=0, le=5, source="-")
    actuation_pressure_pa: float = _f(
        33e3,
        "Pa",
        "gauge pressure the chamber is held at before release",
        gt=0,
        source="calibrated to the paper's figure 1 (swing 50 deg; 35 kPa before the chamber"
        " moment acted at its true arm)",
    )
    settle_s: float = _f(
        1.0, "s", "settling time before release (heavily damped)", gt=0, source="-"
    )
    pre_release_s: float = _f(0.1, "s", "samples logged before the release", ge=0, source="-")
    duration_s: float = _f(2.0, "s", "samples logged after the release", gt=0, source="-")

    def __post_init__(self) -> None:
        _validate_fields("experiment", self)


# Largest stable step times omega_max, for each integrator with explicit joint stiffness (MuJoCo's
# Euler, implicit and implicitfast treat damping implicitly but stiffness explicitly: semi-implicit
# Euler, stable for omega h < 2; RK4 reaches 2 sqrt(2) on the imaginary axis). The margin keeps
# the step 20% below the limit measured with zero damping (scripts/stability_limit.py).
_STABLE_OMEGA_H = {"implicitfast": 2.0, "implicit": 2.0, "Euler": 2.0, "RK4": 2.0 * math.sqrt(2)}
STABILITY_MARGIN = 0.8
# Longest run a command accepts [control samples]: 5.5 h at 20 ms, far beyond any experiment,
# checked up front so a typo in a duration fails in one line rather than in the allocator.
MAX_SAMPLES = 1_000_000


def stable_step_limit_s(body: BodyConfig, integrator: str) -> float:
    """The largest physics step [s] the config accepts for ``body`` with ``integrator``."""
    from twin.physics.body import fastest_mode_hz  # the builder imports this module

    omega = 2 * math.pi * fastest_mode_hz(body)
    return STABILITY_MARGIN * _STABLE_OMEGA_H[integrator] / omega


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
        limit = stable_step_limit_s(self.body, sim.integrator)
        if sim.physics_dt_s > limit:
            from twin.physics.body import fastest_mode_hz

            raise ConfigError(
                f"sim.physics_dt_s = {sim.physics_dt_s:g} s; allowed: <= {limit:.3g} s for"
                f" {self.body.n_segments} segments with {sim.integrator}"
                f" (fastest mode {fastest_mode_hz(self.body):.0f} Hz, stable below"
                f" {_STABLE_OMEGA_H[sim.integrator]:.3g}/omega, {STABILITY_MARGIN:g} of that"
                " allowed)"
            )
        ratio = sim.control_period_s / sim.physics_dt_s
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ConfigError(
                f"sim.control_period_s = {sim.control_period_s:g} s is not an integer multiple of"
                f" sim.physics_dt_s = {sim.physics_dt_s:g} s (ratio {ratio:.6g}); allowed: an"
                " integer multiple (refused rather than rounded)"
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
                    " allowed: an integer multiple"
                )

        ex = self.experiment
        if ex.actuation_pressure_pa > self.pneumatics.supply_pressure_pa:
            raise ConfigError(
                f"experiment.actuation_pressure_pa = {ex.actuation_pressure_pa:g} Pa; allowed:"
                f" <= pneumatics.supply_pressure_pa = {self.pneumatics.supply_pressure_pa:g} Pa"
            )
        run_s = ex.settle_s + ex.pre_release_s + ex.duration_s
        if run_s / sim.control_period_s > MAX_SAMPLES:
            raise ConfigError(
                f"experiment settle_s + pre_release_s + duration_s = {run_s:g} s is"
                f" {run_s / sim.control_period_s:.3g} samples; allowed: at most {MAX_SAMPLES:.0e}"
                f" samples ({MAX_SAMPLES * sim.control_period_s:g} s at Ts ="
                f" {sim.control_period_s:g} s)"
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


def load_config(path: str | Path, base: TwinConfig | None = None) -> TwinConfig:
    """Read a TOML file of ``[section]`` tables over ``base`` (default: the paper preset)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file {str(path)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {str(path)!r} is not valid TOML: {exc}") from None
    cfg = base or preset("paper")
    name = data.pop("name", cfg.name)
    if not isinstance(name, str):
        raise ConfigError(f"name = {name!r}; allowed: a string")
    overrides: dict[str, Any] = {}
    for section, table in data.items():
        if section not in SECTIONS or not isinstance(table, dict):
            raise ConfigError(
                f"unknown config section {section!r} in {str(path)!r};"
                f" allowed: {', '.join(SECTIONS)}"
            )
        for k, v in table.items():
            overrides[f"{section}.{k}"] = v
    return replace(cfg.with_overrides(overrides), name=name)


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
