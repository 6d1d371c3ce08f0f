"""What the config's body section implies (SI units): the section, bending and shear stiffness,
masses, the per-joint stiffness and damping of the chain, and the nominal chamber positions.

Below the config (it reads a ``BodyConfig``, never builds a model): the MJCF builder
(``twin.physics.body``), the modal analysis (``twin.physics.modes``) and the reports use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from twin.physics.cross_section import BendingSection, Section
from twin.plant import CHAMBER_SPACING_RAD, N_CHAMBERS

if TYPE_CHECKING:
    from twin.physics.sections import BodyConfig


@dataclass(frozen=True)
class BodyProperties:
    """Properties derived from the config (SI units)."""

    section: Section
    bending_stiffness_nm2: float  # E I of the nominal section
    shear_stiffness_n: float  # kappa G A
    body_mass_kg: float  # silicone above the clamp
    moving_mass_kg: float  # silicone above the first joint + plate
    total_mass_kg: float  # silicone above the clamp + plate
    segment_length_m: float
    joint_stiffness_nm_rad: float  # E I / l
    joint_damping_nms_rad: float  # beta E I / l
    shear_joint_stiffness_n_m: float  # kappa G A / l
    bend_per_pa_rad: float  # M L / (E I) per pascal in one chamber, no gravity
    chamber_areas_m2: tuple[float, ...]  # A_i with the manufacturing deviations (the gas model's)
    bending: BendingSection  # principal axes, EI_1, EI_2, lever arms (with deviations)

    @classmethod
    def of(cls, body: BodyConfig) -> BodyProperties:
        s = Section.of(body)
        ei = body.youngs_modulus_pa * s.second_moment_m4
        kga = body.shear_coefficient * body.shear_modulus_pa * s.area_m2
        l = body.length_m / body.n_segments
        bend = _symmetric_bending(body, ei) if body.symmetric else BendingSection.of(body)
        area = math.pi * body.outer_diameter_m**2 / 4 - sum(bend.chamber_areas_m2)
        m_body = body.density_kg_m3 * area * body.length_m
        k = ei / l
        return cls(
            section=s,
            bending_stiffness_nm2=ei,
            shear_stiffness_n=kga,
            body_mass_kg=m_body,
            moving_mass_kg=m_body * (1 - 0.5 / body.n_segments) + body.plate_mass_kg,
            total_mass_kg=m_body + body.plate_mass_kg,
            segment_length_m=l,
            joint_stiffness_nm_rad=k,
            joint_damping_nms_rad=body.damping_beta_s * k,
            shear_joint_stiffness_n_m=kga / l,
            bend_per_pa_rad=s.chamber_area_m2 * body.chamber_radius_m * body.length_m / ei,
            chamber_areas_m2=bend.chamber_areas_m2,
            bending=bend,
        )


def _symmetric_bending(body: BodyConfig, ei: float) -> BendingSection:
    """The nominal section in the same form as ``BendingSection.of`` (axes x, y; no offsets)."""
    xy = tuple(chamber_xy(body, i) for i in range(N_CHAMBERS))
    return BendingSection(
        neutral_axis_m=(0.0, 0.0),
        axes=((1.0, 0.0), (0.0, 1.0)),
        ei_nm2=(ei, ei),
        chamber_areas_m2=(math.pi * body.chamber_diameter_m**2 / 4,) * N_CHAMBERS,
        chamber_xy_m=xy,
        lever_arms_m=tuple((y, -x) for x, y in xy),
    )


def chamber_xy(body: BodyConfig, i: int) -> tuple[float, float]:
    """Nominal chamber centre (x, y) [m] at azimuth 60 deg * i."""
    a = i * CHAMBER_SPACING_RAD
    # rounded so that the generated MJCF shows 0 rather than 1e-18
    return round(body.chamber_radius_m * math.cos(a), 12), round(
        body.chamber_radius_m * math.sin(a), 12
    )
