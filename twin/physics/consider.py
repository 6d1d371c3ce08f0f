"""The consider priors of calibration's robust interval (``twin.calibration.structure``): how
far a robot plausibly deviates from the twin's structure in what calibration does not fit.
Typed as the config's sections are (unit, range, source; ``twin calibrate --consider-*`` sets
them), SI inside. Not a part of ``TwinConfig``: they describe the doubt about a twin, not a twin."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from twin.physics.fields import quantity, range_text, validate_fields


@dataclass(frozen=True)
class ConsiderPriors:
    """Prior standard deviations of the quantities the consider covariance includes; 0 (or
    False) leaves a term out (no twin run for it)."""

    area_sigma: float = quantity(
        0.03,
        "-",
        "prior std of each near chamber's relative area deviation",
        ge=0.0,
        le=0.5,
        source="a few % plausible for cast silicone (body.chamber_area_deviation)",
    )
    radius_sigma: float = quantity(
        0.02,
        "-",
        "prior std of each near chamber's relative radial-position deviation",
        ge=0.0,
        le=0.2,
        source="a core pin offset of ~0.2 mm at 11 mm (body.chamber_radius_deviation)",
    )
    wall_sigma: float = quantity(
        0.05,
        "-",
        "prior std of each near chamber's relative wall-modulus deviation",
        ge=0.0,
        le=0.5,
        source="uneven mixing or curing (body.wall_stiffness_deviation)",
    )
    bias_sigma_rad: float = quantity(
        math.radians(0.2),
        "rad",
        "prior std of a constant offset on the measured angle",
        ge=0.0,
        le=math.radians(10.0),
        source="an orientation sensor's mounting / zero offset",
    )
    segments: bool = quantity(
        True,
        "-",
        "consider twice the segments (the continuum's side of the twin), with its whole effect",
        source="the twin's rigid disks stand for a continuous body",
    )
    shear: bool = quantity(
        True,
        "-",
        "consider the shear flag toggled, with its whole effect",
        source="a short soft body shears (Timoshenko)",
    )

    def __post_init__(self) -> None:
        validate_fields("consider", self)

    def to_dict(self) -> dict[str, float | bool]:
        """SI values by field name (calibration.json)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


# command-line flag, field, factor from the flag's unit to SI, the flag's unit
FLAGS: tuple[tuple[str, str, float, str], ...] = (
    ("--consider-area-sigma", "area_sigma", 1.0, "(relative)"),
    ("--consider-radius-sigma", "radius_sigma", 1.0, "(relative)"),
    ("--consider-wall-sigma", "wall_sigma", 1.0, "(relative)"),
    ("--consider-bias-deg", "bias_sigma_rad", math.radians(1.0), "deg"),
)


def flag_error(flag: str, value: float) -> str | None:
    """One line naming ``flag``, its ``value`` (in the flag's unit) and the allowed range, or
    None when the value is allowed."""
    for name, fname, to_si, unit in FLAGS:
        if name != flag:
            continue
        md = {f.name: f.metadata for f in fields(ConsiderPriors)}[fname]
        lo, hi = md["ge"] / to_si, md["le"] / to_si
        if math.isfinite(value) and lo <= value <= hi:
            return None
        shown = {"ge": lo, "le": hi, "gt": None, "lt": None}
        return f"{flag} = {value:g}; allowed: {range_text(shown)} {unit}"
    raise KeyError(flag)
