"""Continuum beam references for the twin: cantilever natural frequencies with a tip body.

Independent of MuJoCo: the beam ODE is propagated along the span by its transfer matrix (exact
for constant coefficients; 60 piecewise-constant pieces with gravity) and the frequency is
the root of the tip boundary-condition determinant. One formulation covers
Euler-Bernoulli (``rotary=False, shear=False``), Rayleigh (rotary inertia of the section) and
Timoshenko (plus shear flexibility), a rigid tip body (mass m_t, rotary inertia J_t about its
centre, centre e above the beam end), and gravity along the axis (the upright column is
compressed by the weight above each section, N(x) < 0).

State along x (harmonic amplitudes at frequency w): [w, psi, M, R], with psi the section rotation,
M = EI psi' the bending moment, R = S + N w' the transverse force in the fixed frame
(S = kGA (w' - psi) the shear force):

    psi' = M / EI
    w'   = (psi + R / kGA) / (1 + N / kGA)      (w' = psi when shear is off)
    M'   = -S - rhoI w^2 psi                   (rotary inertia)
    R'   = -rhoA w^2 w

Clamped base: w = psi = 0. Tip: R(L) = w^2 m_t (w + e psi), and
M(L) = w^2 (m_t e (w + e psi) + J_t psi) + g m_t e psi (the weight of an offset tip body),
both from integrating the field equations across the lumped tip body.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm
from scipy.optimize import brentq


@dataclass(frozen=True)
class BeamSpec:
    """A uniform cantilever with a rigid tip body (SI units)."""

    length_m: float
    ei_nm2: float  # bending stiffness E I
    rho_a_kg_m: float  # mass per length
    rho_i_kg_m: float = 0.0  # rotary inertia per length (density * I); 0 = Euler-Bernoulli
    kga_n: float = math.inf  # shear stiffness kappa G A; inf = no shear flexibility
    tip_mass_kg: float = 0.0
    tip_inertia_kg_m2: float = 0.0  # about the tip body's centre, about a diameter
    tip_offset_m: float = 0.0  # tip body's centre above the beam end
    gravity_m_s2: float = 0.0  # 9.81 for an upright column

    def axial_force(self, x: float) -> float:
        """Axial tension [N] at x (negative: compression by the weight above)."""
        return -self.gravity_m_s2 * (self.tip_mass_kg + self.rho_a_kg_m * (self.length_m - x))


def _field_matrix(spec: BeamSpec, w2: float, n_axial: float) -> np.ndarray:
    """d/dx [w, psi, M, R] = A [w, psi, M, R] at axial tension ``n_axial`` [N]."""
    ei, kga, ra, ri = spec.ei_nm2, spec.kga_n, spec.rho_a_kg_m, spec.rho_i_kg_m
    a = np.zeros((4, 4))
    if math.isfinite(kga):
        c = 1.0 / (1.0 + n_axial / kga)
        a[0, 1], a[0, 3] = c, c / kga  # w' = (psi + R / kGA) / (1 + N / kGA)
        s_psi, s_r = kga * (c - 1.0), c  # S = kGA (w' - psi)
    else:
        a[0, 1] = 1.0  # w' = psi
        s_psi, s_r = -n_axial, 1.0  # S = R - N w'
    a[1, 2] = 1.0 / ei
    a[2, 1] = -s_psi - ri * w2
    a[2, 3] = -s_r
    a[3, 0] = -ra * w2
    return a


# the axial force varies along the span only with gravity: piecewise-constant pieces then
_GRAVITY_PIECES = 60


def _transfer(spec: BeamSpec, w2: float) -> np.ndarray:
    """Field transfer matrix from the base to the tip (exact without gravity)."""
    if spec.gravity_m_s2 == 0.0:
        return expm(_field_matrix(spec, w2, 0.0) * spec.length_m)
    h = spec.length_m / _GRAVITY_PIECES
    t = np.eye(4)
    for i in range(_GRAVITY_PIECES):
        t = expm(_field_matrix(spec, w2, spec.axial_force((i + 0.5) * h)) * h) @ t
    return t


def _tip_residual(spec: BeamSpec, omega: float) -> float:
    w2 = omega * omega
    t = _transfer(spec, w2)
    mt, e, jt = spec.tip_mass_kg, spec.tip_offset_m, spec.tip_inertia_kg_m2
    cols = []
    for j in (2, 3):  # clamped base: w = psi = 0; unit M or unit R
        w, psi, m, r = t[:, j]
        bc1 = r - w2 * mt * (w + e * psi)
        bc2 = m - w2 * (mt * e * (w + e * psi) + jt * psi) - spec.gravity_m_s2 * mt * e * psi
        cols.append((bc1, bc2))
    return cols[0][0] * cols[1][1] - cols[0][1] * cols[1][0]


def natural_frequencies_hz(
    spec: BeamSpec, count: int = 2, f_max_hz: float | None = None
) -> list[float]:
    """The first ``count`` bending natural frequencies [Hz] (roots of the tip determinant)."""
    # scan upward from well below the static-stiffness estimate
    k_tip = 3.0 * spec.ei_nm2 / spec.length_m**3
    m_eff = spec.tip_mass_kg + 0.236 * spec.rho_a_kg_m * spec.length_m
    f_est = math.sqrt(k_tip / m_eff) / (2 * math.pi)
    f_max = f_max_hz or f_est * 60.0
    roots: list[float] = []
    fa = f_est * 0.2
    va = _tip_residual(spec, 2 * math.pi * fa)
    while fa < f_max and len(roots) < count:
        fb = fa * 1.08  # bending modes are spread far wider than 8%
        vb = _tip_residual(spec, 2 * math.pi * fb)
        if va == 0.0 or va * vb < 0:
            root = brentq(
                lambda f: _tip_residual(spec, 2 * math.pi * f), fa, fb, xtol=1e-12, rtol=1e-12
            )
            roots.append(float(root))
        fa, va = fb, vb
    return roots


def euler_bernoulli_tip_mass_f1_hz(
    length_m: float, ei: float, rho_a: float, tip_mass: float
) -> float:
    """Closed-form characteristic equation of a cantilever with a point tip mass (no gravity).

    1 + cos(bL) cosh(bL) + mu bL (cos(bL) sinh(bL) - sin(bL) cosh(bL)) = 0, mu = m_t / (rho A L).
    """
    mu = tip_mass / (rho_a * length_m)

    def g(bl: float) -> float:
        return (
            1
            + math.cos(bl) * math.cosh(bl)
            + mu * bl * (math.cos(bl) * math.sinh(bl) - math.sin(bl) * math.cosh(bl))
        )

    bl = brentq(g, 0.3, 1.8751041 + 1e-9, xtol=1e-14)
    beta = bl / length_m
    return beta**2 * math.sqrt(ei / rho_a) / (2 * math.pi)


GREENHILL_QL3_EI = 7.837347  # (q L^3 / EI) at which a clamped column buckles under its own weight


def column_buckling_factor(
    length_m: float, ei_nm2: float, weight_per_length_n_m: float, tip_weight_n: float
) -> float:
    """Load factor at which an upright clamped-free column buckles under its weight (closed form).

    Small deflection slope theta(s), s from the clamp: EI theta'' + (P + q (L - s)) theta = 0,
    theta(0) = 0 (clamped), theta'(L) = 0 (no moment at the free end), q the weight per length,
    P the tip weight. With x = L - s + P / q it is Airy's equation theta'' = -(q / EI) x theta,
    theta = a Ai(-alpha x) + b Bi(-alpha x), alpha = (lambda q / EI)^(1/3), and the two
    conditions give Ai'(z_c) Bi(z_0) - Bi'(z_c) Ai(z_0) = 0 with z_c = -alpha P / q,
    z_0 = -alpha (L + P / q) (P = 0: Greenhill's q L^3 / EI = 7.837; q = 0: Euler's
    P = pi^2 EI / (4 L^2)). Returns the smallest lambda > 0 (both loads scaled together):
    > 1 stands, <= 1 buckles under its own weight.
    """
    from scipy.special import airy

    q, p, length = weight_per_length_n_m, tip_weight_n, length_m
    lam_p = math.pi**2 * ei_nm2 / (4 * length**2 * p) if p > 0 else math.inf
    if q <= 0:
        return lam_p
    lam_q = GREENHILL_QL3_EI * ei_nm2 / (q * length**3)
    lam_lo = 1.0 / (1.0 / lam_q + 1.0 / lam_p)  # Dunkerley: a lower bound of the true factor
    c = p / q

    def det(lam: float) -> float:
        alpha = (lam * q / ei_nm2) ** (1.0 / 3.0)
        _, aip_c, _, bip_c = airy(-alpha * c)
        ai_0, _, bi_0, _ = airy(-alpha * (length + c))
        return float(aip_c * bi_0 - bip_c * ai_0)

    grid = np.linspace(0.99 * lam_lo, 1.001 * min(lam_q, lam_p), 400)
    values = [det(x) for x in grid]
    for a, b, fa, fb in zip(grid[:-1], grid[1:], values[:-1], values[1:], strict=True):
        if fa == 0.0:
            return float(a)
        if fa * fb < 0:
            return float(brentq(det, a, b, xtol=1e-12 * b))
    return float(min(lam_q, lam_p))  # pragma: no cover - the root lies in the bracket
