"""The body's cross-section with its six chambers: area, bending stiffness, chamber lever arms.

Nominal (symmetric) section: a disk of diameter D with six round holes of diameter d at radius r,
60 degrees apart; its second moment is the same about every diameter (six-fold symmetry).

With manufacturing deviations (``BodyConfig.chamber_area_deviation``, ``chamber_radius_deviation``,
``wall_stiffness_deviation``, fractions per chamber) the section is split into six 60-degree
sectors, sector i centred on chamber i's azimuth 60 deg * i, of modulus E (1 + s_i), each holding
hole i of area A (1 + a_i) at radius r (1 + e_i). Plane sections in pure bending then give

    neutral axis c = sum E_k Q_k / sum E_k A_k  (modulus-weighted centroid, Q = first moment)
    K = sum_k E_k  int_k [[(y-cy)^2, -(y-cy)(x-cx)], [-(y-cy)(x-cx), (x-cx)^2]] dA

the stiffness for the rotation (theta_x, theta_y) of a section per unit length. Its eigenvectors are
the principal bending axes (the body model's hinge axes) and its eigenvalues the principal EI.
A chamber's lever arm about a hinge axis u is (u x (p_i - c))_z: the chamber's elongation per
radian of that hinge. Sector integrals are closed forms over the circular sector; the holes
(their half-angle asin(d/2r) < 30 deg, which the config's wall checks guarantee) stay inside their
sectors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from twin.plant import CHAMBER_SPACING_RAD, N_CHAMBERS

if TYPE_CHECKING:
    from twin.physics.sections import BodyConfig


@dataclass(frozen=True)
class Section:
    """Nominal cross-section of the body with its six chambers (SI units)."""

    area_m2: float  # silicone area
    second_moment_m4: float  # I about any diameter (6-fold symmetry makes it isotropic)
    chamber_area_m2: float  # one chamber's area (the pressure acts on it)

    @classmethod
    def of(cls, body: BodyConfig) -> Section:
        d_out, d_ch, r_ch = body.outer_diameter_m, body.chamber_diameter_m, body.chamber_radius_m
        a_ch = math.pi * d_ch**2 / 4
        area = math.pi * d_out**2 / 4 - N_CHAMBERS * a_ch
        # Parallel axis over the six chambers: sum of y_i^2 over 60-degree spacing = 3 r^2.
        i_holes = N_CHAMBERS * math.pi * d_ch**4 / 64 + a_ch * (N_CHAMBERS / 2) * r_ch**2
        return cls(area, math.pi * d_out**4 / 64 - i_holes, a_ch)


@dataclass(frozen=True)
class BendingSection:
    """Bending of the (possibly asymmetric) section: principal axes, EI, chamber lever arms (SI)."""

    neutral_axis_m: tuple[float, float]  # (cx, cy) of the modulus-weighted centroid
    axes: tuple[tuple[float, float], tuple[float, float]]  # unit hinge axes u1, u2 in the xy plane
    ei_nm2: tuple[float, float]  # principal bending stiffness about u1, u2
    chamber_areas_m2: tuple[float, ...]  # A_i
    chamber_xy_m: tuple[tuple[float, float], ...]  # chamber centres p_i
    lever_arms_m: tuple[tuple[float, float], ...]  # per chamber: (u1 x d)_z, (u2 x d)_z, d = p - c

    @classmethod
    def of(cls, body: BodyConfig) -> BendingSection:
        big_r = body.outer_diameter_m / 2
        a_nom = math.pi * body.chamber_diameter_m**2 / 4
        half = CHAMBER_SPACING_RAD / 2
        ea = 0.0
        eq = np.zeros(2)
        s = np.zeros((2, 2))  # sum E int [[x^2, xy], [xy, y^2]] dA about the origin
        areas, centres = [], []
        for i in range(N_CHAMBERS):
            a = i * CHAMBER_SPACING_RAD
            e_k = body.youngs_modulus_pa * (1.0 + body.wall_stiffness_deviation[i])
            a_h = a_nom * (1.0 + body.chamber_area_deviation[i])
            r_h = body.chamber_radius_m * (1.0 + body.chamber_radius_deviation[i])
            p = np.array([r_h * math.cos(a), r_h * math.sin(a)])
            areas.append(a_h)
            centres.append((float(p[0]), float(p[1])))
            # circular sector a +- 30 deg of radius R, closed forms
            area_s = half * big_r**2
            q_s = (2 * big_r**3 / 3) * math.sin(half) * np.array([math.cos(a), math.sin(a)])
            c2 = math.sin(2 * half) / 2 * math.cos(2 * a)
            ixx = big_r**4 / 4 * (half + c2)  # int x^2
            iyy = big_r**4 / 4 * (half - c2)  # int y^2
            ixy = big_r**4 / 8 * math.sin(2 * a) * math.sin(2 * half)
            own = a_h**2 / (4 * math.pi)  # pi rho^4 / 4 of a round hole of area a_h
            ea += e_k * (area_s - a_h)
            eq += e_k * (q_s - a_h * p)
            s += e_k * (
                np.array([[ixx, ixy], [ixy, iyy]])
                - np.array([[own + a_h * p[0] ** 2, a_h * p[0] * p[1]],
                            [a_h * p[0] * p[1], own + a_h * p[1] ** 2]])
            )  # fmt: skip
        c = eq / ea
        s_c = s - ea * np.outer(c, c)
        # rotation theta_x strains fibre (x, y) by theta_x (y - cy), theta_y by -(x - cx)
        k = np.array([[s_c[1, 1], -s_c[0, 1]], [-s_c[0, 1], s_c[0, 0]]])
        w, v = np.linalg.eigh(k)
        axes = tuple((float(v[0, j]), float(v[1, j])) for j in range(2))
        arms = []
        for px, py in centres:
            dx, dy = px - c[0], py - c[1]
            arms.append(tuple(float(ux * dy - uy * dx) for ux, uy in axes))
        return cls(
            neutral_axis_m=(float(c[0]), float(c[1])),
            axes=axes,  # type: ignore[arg-type]
            ei_nm2=(float(w[0]), float(w[1])),
            chamber_areas_m2=tuple(areas),
            chamber_xy_m=tuple(centres),
            lever_arms_m=tuple(arms),  # type: ignore[arg-type]
        )
