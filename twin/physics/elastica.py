"""Large-deflection reference: the planar elastica of the upright body under its chamber moment.

Independent of MuJoCo. An inextensible, unshearable cantilever of length L and bending stiffness
EI, clamped upright at s = 0, bent in one plane; theta(s) is the tangent's angle from vertical and
x(s) the horizontal position (x' = sin theta). Loads: a pressurised chamber's uniform internal
moment M0 = p A r (the same at every section, at any bend), the body's own weight per length
rho A g and a rigid tip body of mass m_t whose centre sits e above the beam end along the end
tangent. The moment balance of everything above section s,

    EI theta'(s) = M0 + int_s^L rho A g (x(t) - x(s)) dt + m_t g (x(L) + e sin theta(L) - x(s)),

differentiated once gives the boundary-value problem

    EI theta'' = -g (rho A (L - s) + m_t) sin theta,   theta(0) = 0,
    EI theta'(L) = M0 + m_t g e sin theta(L),

solved by shooting on the tip angle theta(L): integrate from the tip down to the clamp
(``scipy.integrate.solve_ivp``, tight tolerances) and find the theta(L) that gives theta(0) = 0.
Limits with closed forms (the tests): no gravity, theta(L) = M0 L / EI exactly; a weightless beam
with a point tip mass and a small moment, the beam-column result theta(L) = M0 tan(kL) / (EI k),
k^2 = m_t g / EI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.integrate import solve_ivp
from scipy.optimize import brentq


@dataclass(frozen=True)
class ElasticaSpec:
    """An upright cantilever with a rigid tip body (SI units)."""

    length_m: float
    ei_nm2: float
    mass_per_length_kg_m: float = 0.0  # rho A
    tip_mass_kg: float = 0.0
    tip_offset_m: float = 0.0  # tip body's centre above the beam end, along the end tangent
    gravity_m_s2: float = 9.81


def _theta_at_clamp(spec: ElasticaSpec, moment_nm: float, theta_tip: float) -> float:
    g, ln, ei = spec.gravity_m_s2, spec.length_m, spec.ei_nm2
    w, mt = spec.mass_per_length_kg_m, spec.tip_mass_kg
    curv_tip = (moment_nm + mt * g * spec.tip_offset_m * math.sin(theta_tip)) / ei

    def rhs(s: float, y: list[float]) -> list[float]:
        return [y[1], -g * (w * (ln - s) + mt) * math.sin(y[0]) / ei]

    sol = solve_ivp(rhs, (ln, 0.0), [theta_tip, curv_tip], method="DOP853", rtol=1e-12, atol=1e-14)
    return float(sol.y[0, -1])


def tip_angle_rad(spec: ElasticaSpec, moment_nm: float) -> float:
    """Tip angle theta(L) [rad] under the uniform chamber moment ``moment_nm`` [N m]."""
    if moment_nm == 0.0:
        return 0.0
    sign = 1.0 if moment_nm > 0 else -1.0
    m0 = abs(moment_nm)
    lo, hi = 0.0, m0 * spec.length_m / spec.ei_nm2  # gravity only adds to the bend
    while _theta_at_clamp(spec, m0, hi) < 0.0:
        lo, hi = hi, hi * 1.5
        if hi > math.pi:
            raise ValueError("the column buckles or bends past 180 deg: no upright equilibrium")
    root = brentq(lambda t: _theta_at_clamp(spec, m0, t), lo, hi, xtol=1e-14, rtol=1e-13)
    return sign * root
