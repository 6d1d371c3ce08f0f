"""Which config keys are calibrated, their bounds and their normalised coordinates.

The hard bounds are the config's own field ranges (``gt``/``ge``/``lt``/``le`` in the field
metadata of ``twin.physics.config``). Most ranges are open above (E > 0), which is no bound for an
optimiser, so the search box is the range intersected with a factor ``SPAN`` (log parameters) or
``SPAN`` scales (linear parameters) around the starting value.

Positive physical magnitudes (moduli, masses, damping, conductances) are fitted as z = ln(v / v0);
time shifts and offsets (valve delay, sensor latency, bias), whose true value may be 0, as
z = (v - v0) / scale with scale = |v0|, or a quarter control period for a zero time.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass

import numpy as np

from twin.calibration.log import CalibrationError
from twin.physics.config import SECTIONS, ConfigError, TwinConfig, resolve_key
from twin.physics.consider import ConsiderPriors

DEFAULT_KEYS = (
    "body.youngs_modulus_pa",
    "body.damping_beta_s",
    "body.plate_mass_kg",
    "pneumatics.inflate_conductance_m3_s_pa",
    "pneumatics.exhaust_conductance_m3_s_pa",
    "pneumatics.valve_delay_s",
    "sensor.latency_s",
)
# replaying measured pressures bypasses the valve path: its parameters are not in the data
DEFAULT_KEYS_PRESSURES = (
    "body.youngs_modulus_pa",
    "body.damping_beta_s",
    "body.plate_mass_kg",
    "sensor.latency_s",
)
LATENCY_KEY = "sensor.latency_s"
LINEAR_KEYS = frozenset({"pneumatics.valve_delay_s", "sensor.latency_s", "sensor.bias_rad"})
# one chamber's element of a per-chamber tuple: "body.chamber_area_deviation[2]"
_INDEXED = re.compile(r"^(?P<key>[^\[\]]+)\[(?P<i>\d+)\]$")
DEVIATION_SCALE = 0.01  # the normalised step of a relative per-chamber deviation
SPAN = 100.0  # log parameters: search within v0 / SPAN .. v0 * SPAN
LINEAR_SPAN = 20.0  # linear parameters: within v0 +- LINEAR_SPAN * scale


@dataclass(frozen=True)
class ParamSpec:
    key: str  # "section.name"
    section: str
    name: str
    unit: str
    initial: float  # SI
    log: bool  # z = ln(v / v0) if True, else z = (v - v0) / scale
    scale: float  # linear scale [unit] (1 for log parameters)
    lower: float  # search bounds, SI
    upper: float

    def to_value(self, z: float) -> float:
        return self.initial * math.exp(z) if self.log else self.initial + z * self.scale

    def to_z(self, v: float) -> float:
        return math.log(v / self.initial) if self.log else (v - self.initial) / self.scale

    def dvalue_dz(self, z: float) -> float:
        return self.to_value(z) if self.log else self.scale

    @property
    def z_bounds(self) -> tuple[float, float]:
        return self.to_z(self.lower), self.to_z(self.upper)


# a per-chamber deviation's prior (ConsiderPriors field) sets the scale its std is judged on
_PRIOR_FIELD = {
    "chamber_area_deviation": "area_sigma",
    "chamber_radius_deviation": "radius_sigma",
    "wall_stiffness_deviation": "wall_sigma",
}


def std_scale(spec: ParamSpec, priors: ConsiderPriors | None = None) -> float | None:
    """The scale [SI] a linear parameter's std is judged on (``identifiability``: not
    determined when std exceeds it), independent of the estimate, whose true value may be 0:
    a per-chamber deviation's prior sigma (``priors``; the default ``ConsiderPriors`` where it
    is 0 or None), a time or offset's start |v0| (a quarter control period for a zero time,
    0.01 rad for a zero angle). None for a log parameter: a positive magnitude's scale is its
    value (std_z > 1)."""
    if spec.log:
        return None
    prior_field = _PRIOR_FIELD.get(spec.name) if _INDEXED.match(spec.key) else None
    if prior_field is not None:
        sigma = getattr(priors, prior_field) if priors is not None else 0.0
        return float(sigma or getattr(ConsiderPriors(), prior_field))
    return spec.scale


def parse_keys(keys: str | list[str] | tuple[str, ...] | None, mode: str) -> list[str]:
    """``"section.key,..."`` (or a list) to full keys; None -> the defaults of ``mode``."""
    if keys is None:
        return list(DEFAULT_KEYS if mode == "valves" else DEFAULT_KEYS_PRESSURES)
    if isinstance(keys, str):
        keys = [k.strip() for k in keys.split(",") if k.strip()]
    out = []
    for k in keys:
        m = _INDEXED.match(k)
        try:
            section, name = resolve_key(m["key"] if m else k)
        except ConfigError as exc:
            raise CalibrationError(f"parameter {k!r}: {exc}") from None
        full = f"{section}.{name}"
        if m:
            default = _field(section, name).default
            if not isinstance(default, tuple):
                raise CalibrationError(
                    f"parameter {k!r}: {full} is a single number; allowed: an index only on a"
                    " per-chamber tuple (e.g. body.chamber_area_deviation[0..5])"
                )
            if not 0 <= int(m["i"]) < len(default):
                raise CalibrationError(
                    f"parameter {k!r}: index {m['i']}; allowed: 0..{len(default) - 1}"
                )
            full = f"{full}[{int(m['i'])}]"
        if full in out:
            raise CalibrationError(f"parameter {full} given twice")
        out.append(full)
    if not out:
        raise CalibrationError("parameters = ''; allowed: one or more section.key")
    return out


def _field(section: str, name: str) -> dataclasses.Field:
    return next(f for f in dataclasses.fields(SECTIONS[section]) if f.name == name)


def make_specs(cfg: TwinConfig, keys: list[str], dt: float) -> list[ParamSpec]:
    """Specs of ``keys`` starting from ``cfg``; ``dt`` [s] scales zero-valued times."""
    specs = []
    for key in keys:
        m = _INDEXED.match(key)
        section, name = (m["key"] if m else key).split(".", 1)
        f = _field(section, name)
        md = f.metadata
        if m:  # a relative per-chamber deviation: linear, truth often 0
            v0 = float(getattr(getattr(cfg, section), name)[int(m["i"])])
            lower = max(v0 - LINEAR_SPAN * DEVIATION_SCALE, md.get("ge", -1.0))
            upper = min(v0 + LINEAR_SPAN * DEVIATION_SCALE, md.get("le", 1.0))
            specs.append(
                ParamSpec(key, section, name, "-", v0, False, DEVIATION_SCALE, lower, upper)
            )
            continue
        v0 = getattr(getattr(cfg, section), name)
        if isinstance(f.default, bool | str) or md.get("choices") or isinstance(f.default, int):
            raise CalibrationError(
                f"parameter {key} = {v0!r} is not a continuous number; allowed: float fields"
            )
        lo_cfg = md["gt"] if md.get("gt") is not None else md.get("ge")
        hi_cfg = md["lt"] if md.get("lt") is not None else md.get("le")
        lo_open, hi_open = md.get("gt") is not None, md.get("lt") is not None
        v0 = float(v0)
        log = key not in LINEAR_KEYS and v0 > 0 and lo_cfg is not None and lo_cfg >= 0
        if log:
            lower, upper, scale = v0 / SPAN, v0 * SPAN, 1.0
        else:
            unit = md.get("unit", "")
            scale = (
                abs(v0) if v0 != 0 else (dt / 4 if unit == "s" else 0.01 if unit == "rad" else 1.0)
            )
            lower, upper = v0 - LINEAR_SPAN * scale, v0 + LINEAR_SPAN * scale
        if lo_cfg is not None:
            lower = max(lower, lo_cfg * (1 + 1e-9) + (1e-12 if lo_open and lo_cfg == 0 else 0.0))
        if hi_cfg is not None:
            upper = min(upper, hi_cfg * (1 - 1e-9) if hi_open else hi_cfg)
        if not lower <= v0 <= upper:
            raise CalibrationError(f"parameter {key} starts at {v0:g} outside {lower:g}..{upper:g}")
        specs.append(
            ParamSpec(key, section, name, md.get("unit", ""), v0, log, scale, lower, upper)
        )
    return specs


def with_values(cfg: TwinConfig, values: dict[str, float]) -> TwinConfig:
    """``cfg`` with ``{"section.key": SI value}`` set by ``dataclasses.replace`` (no snapping)."""
    by_section: dict[str, dict[str, object]] = {}
    for key, v in values.items():
        m = _INDEXED.match(key)
        section, name = (m["key"] if m else key).split(".", 1)
        if m:
            ch = by_section.setdefault(section, {})
            cur = list(ch.get(name, getattr(getattr(cfg, section), name)))  # type: ignore[arg-type]
            cur[int(m["i"])] = float(v)
            ch[name] = tuple(cur)
        else:
            by_section.setdefault(section, {})[name] = float(v)
    try:
        changes = {s: dataclasses.replace(getattr(cfg, s), **ch) for s, ch in by_section.items()}
        return dataclasses.replace(cfg, **changes)
    except ConfigError as exc:
        raise CalibrationError(str(exc)) from None


def with_latency(cfg: TwinConfig, latency_s: float) -> tuple[TwinConfig, float]:
    """``cfg`` with ``sensor.latency_s`` set to the nearest value the config accepts.

    The twin realises a latency in whole physics steps (its sensor history); the config refuses
    other values, so the fitted latency is snapped to the nearest multiple of
    ``sim.physics_dt_s``. Returns (config, latency written [s]).
    """
    for step in (0.0, cfg.sim.physics_dt_s):
        lat = latency_s if step == 0.0 else round(latency_s / step) * step
        try:
            sensor = dataclasses.replace(cfg.sensor, latency_s=float(lat))
            return dataclasses.replace(cfg, sensor=sensor), float(lat)
        except ConfigError:
            continue
    raise CalibrationError(f"sensor.latency_s = {latency_s:g} s is refused by the config")


def starts(specs: list[ParamSpec], n_starts: int, seed: int, spread: float = 0.4) -> np.ndarray:
    """(n_starts, p) normalised start points: the initial config first, then uniform draws
    within +- ``spread`` (deterministic for ``seed``), kept 1 % of the box inside it."""
    p = len(specs)
    z = np.zeros((max(1, int(n_starts)), p))
    rng = np.random.default_rng(seed)
    if z.shape[0] > 1:
        z[1:] = rng.uniform(-spread, spread, (z.shape[0] - 1, p))
    lo = np.array([s.z_bounds[0] for s in specs])
    hi = np.array([s.z_bounds[1] for s in specs])
    # off the bounds: trust-region reflective takes no step along a parameter that sits on one
    margin = 0.01 * (hi - lo)
    return np.clip(z, lo + margin, hi - margin)
