"""The modal analysis of the body: the chain's mass and stiffness matrices about the straight
pose, its natural frequencies and its buckling margin under gravity.

Numpy only and below the config: ``twin.physics.config`` checks the physics step against the
fastest mode with it, without building a MuJoCo model (``tests/test_twin_body.py`` compares the
matrices with MuJoCo's ``mj_fullM``).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from twin.physics.properties import BodyProperties

if TYPE_CHECKING:
    from twin.physics.sections import BodyConfig


def chain_mass_stiffness(body: BodyConfig) -> tuple[np.ndarray, np.ndarray]:
    """Mass [kg, kg m, kg m^2] and stiffness matrices of one bending plane about the straight pose.

    The coordinates are the hinge angles theta_j [rad] (and, with shear, the slides s_j [m]) of
    the generated MJCF, linearised at qpos0 where the two bending planes decouple. Body k (disk k,
    or the plate after all joints) moves its centre of mass sideways by (c_k - z_j) per radian of
    joint j <= k and 1 m per metre of slide j <= k, and turns by 1 rad per radian, so
    M = sum_k m_k a_k a_k^T + I_k b_k b_k^T. Numpy only, so that the config can check its step
    without building a MuJoCo model (a test compares it with ``mj_fullM``). The hinges' small
    offset to an asymmetric section's neutral axis is left out (it adds a vertical velocity of
    order offset / lever arm of the sideways one).
    """
    p = BodyProperties.of(body)
    n, l = body.n_segments, p.segment_length_m
    r_out = body.outer_diameter_m / 2
    area = math.pi * body.outer_diameter_m**2 / 4 - sum(p.bending.chamber_areas_m2)
    rho_a, rho_i = body.density_kg_m3 * area, body.density_kg_m3 * p.section.second_moment_m4
    z = (np.arange(n) + 0.5) * l  # joint heights
    bodies = []  # (last joint before it, mass, centre-of-mass height, diametral inertia)
    for j in range(n):
        seg = l if j < n - 1 else 0.5 * l
        mass = rho_a * seg
        bodies.append((j, mass, z[j] + seg / 2, rho_i * seg + mass * seg**2 / 12))
    tp, mp = body.plate_thickness_m, body.plate_mass_kg
    if mp > 0:
        bodies.append((n - 1, mp, z[-1] + 0.5 * l + tp / 2, mp * (3 * r_out**2 + tp**2) / 12))
    nq = 2 * n if body.shear else n
    mass_m = np.zeros((nq, nq))
    for last, m_k, c_k, i_k in bodies:
        a = np.zeros(nq)
        b = np.zeros(nq)
        a[: last + 1] = c_k - z[: last + 1]
        b[: last + 1] = 1.0
        if body.shear:
            a[n : n + last + 1] = 1.0
        mass_m += m_k * np.outer(a, a) + i_k * np.outer(b, b)
    k = [max(p.bending.ei_nm2) / l] * n
    if body.shear:
        k += [p.shear_joint_stiffness_n_m] * n
    return mass_m, np.diag(k)


@lru_cache(maxsize=64)
def mode_frequencies_hz(body: BodyConfig) -> tuple[float, ...]:
    """Natural frequencies [Hz] of the undamped chain about the straight pose, ascending.

    The omegas of K v = omega^2 M v (``chain_mass_stiffness``; the stiffer principal plane when
    the section is asymmetric), through a Cholesky factor of M. Gravity is left out: it softens
    the upright column by a few percent in its slowest mode and by far less in the fastest, so
    omitting it errs on the safe side for the stability limit.
    """
    mass_m, k = chain_mass_stiffness(body)
    ci = np.linalg.inv(np.linalg.cholesky(mass_m))
    w2 = np.linalg.eigvalsh(ci @ k @ ci.T)
    # a tuple: the result is cached, so it must not be mutable
    return tuple(float(f) for f in np.sqrt(np.clip(w2, 0.0, None)) / (2 * math.pi))


def fastest_mode_hz(body: BodyConfig) -> float:
    """Highest natural frequency [Hz] of the undamped chain (``mode_frequencies_hz``)."""
    return max(mode_frequencies_hz(body))


@lru_cache(maxsize=64)
def buckling_factor(body: BodyConfig, gravity_m_s2: float = 9.81) -> float:
    """The twin's buckling margin: the factor on gravity at which the upright chain buckles.

    The hinge chain of ``chain_mass_stiffness`` (one bending plane, the weaker one when the
    section is asymmetric; shear slides left out, they lower it by about P / kGA, < 1 % here):
    gravity's potential sum_k m_k g h_k, with h_k = sum_{j<J} l cos(phi_j) + (c_k - z_J)
    cos(phi_J) for body k after joint J and phi_j the absolute angle after hinge j, has the
    Hessian -g sum_k m_k (sum_{j<J} l e_j e_j^T + (c_k - z_J) e_J e_J^T) at the straight pose
    (e_j: ones on hinges 0..j). The chain stands while K + lambda H is positive definite; the
    factor is the smallest such lambda, 1 / the largest eigenvalue of K^-1/2 (-H) K^-1/2.
    > 1 stands; the column reference is ``twin.physics.beam.column_buckling_factor``.
    """
    p = BodyProperties.of(body)
    n, l = body.n_segments, p.segment_length_m
    area = math.pi * body.outer_diameter_m**2 / 4 - sum(p.bending.chamber_areas_m2)
    z = (np.arange(n) + 0.5) * l
    masses = [(j, body.density_kg_m3 * area * (l if j < n - 1 else 0.5 * l)) for j in range(n)]
    centres = [z[j] + (l if j < n - 1 else 0.5 * l) / 2 for j in range(n)]
    if body.plate_mass_kg > 0:
        masses.append((n - 1, body.plate_mass_kg))
        centres.append(z[-1] + 0.5 * l + body.plate_thickness_m / 2)
    tri = np.tril(np.ones((n, n))).T  # column j: e_j (ones on hinges 0..j)
    h = np.zeros((n, n))
    for (last, m_k), c_k in zip(masses, centres, strict=True):
        w = np.full(last, l)
        h += m_k * (tri[:, :last] * w) @ tri[:, :last].T
        h += m_k * (c_k - z[last]) * np.outer(tri[:, last], tri[:, last])
    k = min(p.bending.ei_nm2) / l
    mu = np.linalg.eigvalsh(gravity_m_s2 * h / k)
    return float(1.0 / mu.max()) if mu.max() > 0 else math.inf
