"""The robot's MJCF, built in code from the config, and its section properties.

Body model (see ``assets/soft_parallel_robot/README.md``): a chain of ``N`` rigid disks jointed at
the segment MIDPOINTS, z_j = (j + 1/2) l, l = L / N: the first half segment is in the clamp, the
last half segment carries the top plate. Each node has a PAIR of hinge joints, ``bend{j}_1`` and
``bend{j}_2``, about the section's principal bending axes (x and y when the section is symmetric),
and no twist freedom: the body's torsion mode, far stiffer and faster than bending and never
excited by the chambers, is left out instead of being modelled with a wrong stiffness. Each hinge
stands for one segment of length l, so its stiffness is k = E I / l (this placement converges at
second order). Damping per hinge is beta * k (stiffness-proportional, material loss). Optional
shear flexibility adds two slide joints per node with stiffness kappa G A / l (Timoshenko).

Chambers are FIXED tendons on the hinge angles. Chamber i, centre p_i, lengthens by
(u x (p_i - c))_z per radian of a hinge about the unit axis u through the neutral axis c
(symmetric section: r (sin(a_i) theta_1 - cos(a_i) theta_2), a_i = 60 deg * i), which is exact for
a bent continuum with plane sections (a fibre at distance d from the neutral axis of an arc of
angle phi is d * phi longer). So the tendon length ``ten_length`` is the chamber's ELONGATION
relative to the straight body (zero at ``qpos0``): chamber length = L + ten_length, and the gas
model's volume is V = A_i (L + ten_length) + V_dead. A motor on each tendon with gear = A_i turns
ctrl = gauge pressure [Pa] into the generalised force p A_i times the lever arm on every hinge,
i.e. the chamber's moment p A_i r_i at its true arm at any bend; it bends the top away from the
chamber (toward azimuth 60 deg * i + 180 deg).

``build_mjcf(cfg, legacy=True)`` builds the previous model (ball joints, spatial tendons through
sites 10 mm either side of each joint, whose chord arm shrinks with the bend), kept only as the
reference of the accuracy and speed comparison (``scripts/bench.py``, the body tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from twin.physics.section import BendingSection, Section
from twin.plant import CHAMBER_SPACING_RAD, N_CHAMBERS

# the config imports this module to check the step against the fastest mode: no import cycle
if TYPE_CHECKING:
    from twin.physics.config import BodyConfig, SimConfig, TwinConfig

__all__ = [
    "BendingSection",
    "BodyProperties",
    "Section",
    "build_mjcf",
    "chain_mass_stiffness",
    "fastest_mode_hz",
]

ROBOT_NAME = "soft_parallel_robot"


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


def _g(x: float) -> str:
    return f"{x:.10g}"


def _v(*xs: float) -> str:
    return " ".join(_g(x) for x in xs)


def chamber_xy(body: BodyConfig, i: int) -> tuple[float, float]:
    """Nominal chamber centre (x, y) [m] at azimuth 60 deg * i."""
    a = i * CHAMBER_SPACING_RAD
    # rounded so that the generated MJCF shows 0 rather than 1e-18
    return round(body.chamber_radius_m * math.cos(a), 12), round(
        body.chamber_radius_m * math.sin(a), 12
    )


def build_mjcf(cfg: TwinConfig, *, legacy: bool = False) -> str:
    """The MJCF text of the robot for ``cfg`` (deterministic: the shipped asset is this text).

    ``legacy=True``: the previous ball-joint, spatial-tendon model (symmetric section only), for
    comparisons; the twin never uses it.
    """
    return _build(cfg.body, cfg.sim, cfg.pneumatics.supply_pressure_pa, cfg.name, legacy)


def _build(b: BodyConfig, sim: SimConfig, supply_pa: float, name: str, legacy: bool) -> str:
    p = BodyProperties.of(b)
    bs = p.bending
    n, l = b.n_segments, p.segment_length_m
    r_out = b.outer_diameter_m / 2
    area = math.pi * b.outer_diameter_m**2 / 4 - sum(bs.chamber_areas_m2)
    rho_a, rho_i = b.density_kg_m3 * area, b.density_kg_m3 * p.section.second_moment_m4
    k_axes = [ei / l for ei in bs.ei_nm2]
    gravity = "0 0 -9.81" if sim.gravity else "0 0 0"
    out: list[str] = []
    w = out.append
    w(f'<mujoco model="{ROBOT_NAME}">')
    w("  <!-- generated by twin.physics.body.build_mjcf from the config; do not edit by hand -->")
    w(
        f'  <!-- preset "{name}": L={_g(b.length_m)} m, D={_g(b.outer_diameter_m)} m,'
        f" E={_g(b.youngs_modulus_pa)} Pa, N={n} -->"
    )
    w('  <compiler angle="radian" autolimits="true"/>')
    w(
        f'  <option timestep="{_g(sim.physics_dt_s)}" integrator="{sim.integrator}"'
        f' gravity="{gravity}">'
    )
    # no contacts and no constraints of any kind in this model: skip those pipeline stages
    w(
        '    <flag contact="disable"/>'
        if legacy
        else '    <flag contact="disable" constraint="disable"/>'
    )
    w("  </option>")
    w('  <visual><global offwidth="1280" offheight="960"/></visual>')
    w("  <worldbody>")
    w('    <light pos="0.2 -0.3 0.4" dir="-0.4 0.6 -0.6"/>')
    w(
        f'    <geom name="clamp" type="cylinder" size="{_v(r_out * 1.4, 0.005)}" pos="0 0 -0.005"'
        ' rgba="0.3 0.3 0.3 1" contype="0" conaffinity="0"/>'
    )
    if legacy:
        for i in range(N_CHAMBERS):
            x, y = chamber_xy(b, i)
            w(f'    <site name="ch{i}_base" pos="{_v(x, y, 0.0)}" size="0.001"/>')
    cx, cy = bs.neutral_axis_m
    jpos = "" if (cx, cy) == (0.0, 0.0) else f' pos="{_v(cx, cy, 0.0)}"'
    indent = "    "
    for j in range(n):
        z0 = 0.5 * l if j == 0 else l  # joint j sits at (j + 1/2) l; bodies nest at joints
        seg = l if j < n - 1 else 0.5 * l
        mass = rho_a * seg
        i_diam = rho_i * seg + mass * seg**2 / 12
        w(f'{indent}<body name="disk{j}" pos="{_v(0, 0, z0)}">')
        ind = indent + "  "
        if b.shear:
            ks = p.shear_joint_stiffness_n_m
            for ax, axis in (("x", "1 0 0"), ("y", "0 1 0")):
                w(
                    f'{ind}<joint name="shear{j}_{ax}" type="slide" axis="{axis}"'
                    f' stiffness="{_g(ks)}" damping="{_g(b.damping_beta_s * ks)}"/>'
                )
        if legacy:
            w(f'{ind}<joint name="bend{j}" type="ball" stiffness="{_g(k_axes[0])}"'
              f' damping="{_damping(b, k_axes[0])}"/>')  # fmt: skip
        else:
            # hinge order alternates from node to node: a Cardan pair's second-order twist
            # (theta_1 theta_2 / 2) cancels between neighbours instead of accumulating
            order = (0, 1) if j % 2 == 0 else (1, 0)
            for h in order:
                (ux, uy), k = bs.axes[h], k_axes[h]
                w(
                    f'{ind}<joint name="bend{j}_{h + 1}" type="hinge" axis="{_v(ux, uy, 0)}"{jpos}'
                    f' stiffness="{_g(k)}" damping="{_damping(b, k)}"/>'
                )
        w(
            f'{ind}<inertial pos="{_v(0, 0, seg / 2)}" mass="{_g(mass)}"'
            f' diaginertia="{_v(i_diam, i_diam, 2 * rho_i * seg)}"/>'
        )
        w(
            f'{ind}<geom name="disk{j}" type="cylinder" size="{_v(r_out, seg / 2)}"'
            f' pos="{_v(0, 0, seg / 2)}" mass="0" rgba="0.85 0.75 0.6 0.6"'
            ' contype="0" conaffinity="0"/>'
        )
        if legacy:
            site_z = seg / 2 if j < n - 1 else seg
            for i in range(N_CHAMBERS):
                x, y = chamber_xy(b, i)
                w(f'{ind}<site name="ch{i}_{j}" pos="{_v(x, y, site_z)}" size="0.001"/>')
        indent = ind
    # top plate welded on the last half segment
    tp, mp = b.plate_thickness_m, b.plate_mass_kg
    i_pd = mp * (3 * r_out**2 + tp**2) / 12
    w(f'{indent}<body name="plate" pos="{_v(0, 0, 0.5 * l)}">')
    ind = indent + "  "
    if mp > 0:
        w(
            f'{ind}<inertial pos="{_v(0, 0, tp / 2)}" mass="{_g(mp)}"'
            f' diaginertia="{_v(i_pd, i_pd, mp * r_out**2 / 2)}"/>'
        )
    w(
        f'{ind}<geom name="plate" type="cylinder" size="{_v(r_out, tp / 2)}"'
        f' pos="{_v(0, 0, tp / 2)}"'
        ' mass="0" rgba="0.2 0.4 0.8 1" contype="0" conaffinity="0"/>'
    )
    w(f'{ind}<site name="imu" pos="{_v(0, 0, tp)}" size="0.004"/>')
    w(f"{indent}</body>")
    for j in reversed(range(n)):
        w(f"{'    ' + '  ' * j}</body>")
    w("  </worldbody>")
    w("  <tendon>")
    for i in range(N_CHAMBERS):
        if legacy:
            w(f'    <spatial name="chamber{i}" width="0.0008" rgba="0.9 0.2 0.2 1">')
            w(f'      <site site="ch{i}_base"/>')
            for j in range(n):
                w(f'      <site site="ch{i}_{j}"/>')
            w("    </spatial>")
            continue
        # length = elongation relative to straight: lever arm [m] per radian of each hinge
        w(f'    <fixed name="chamber{i}">')
        for j in range(n):
            for h, arm in enumerate(bs.lever_arms_m[i]):
                if arm != 0.0:
                    w(f'      <joint joint="bend{j}_{h + 1}" coef="{_g(arm)}"/>')
        w("    </fixed>")
    w("  </tendon>")
    w("  <actuator>")
    for i in range(N_CHAMBERS):
        # ctrl = gauge pressure [Pa]; force = A_i * ctrl lengthens the chamber tendon
        w(
            f'    <motor name="pressure{i}" tendon="chamber{i}" gear="{_g(bs.chamber_areas_m2[i])}"'
            f' ctrlrange="0 {_g(supply_pa)}"/>'
        )
    w("  </actuator>")
    w("  <sensor>")
    w('    <framequat name="imu_quat" objtype="site" objname="imu"/>')
    w('    <gyro name="imu_gyro" site="imu"/>')
    w('    <accelerometer name="imu_accel" site="imu"/>')
    w('    <framepos name="tip_pos" objtype="site" objname="imu"/>')
    w("  </sensor>")
    w("</mujoco>")
    return "\n".join(out) + "\n"


def _damping(b: BodyConfig, k: float) -> str:
    c = b.damping_beta_s * k
    quad = b.damping_quadratic * c
    return _g(c) if quad == 0 else _v(c, quad)


def body_names(cfg: TwinConfig) -> list[str]:
    """Names of the moving bodies, base to tip."""
    return [f"disk{j}" for j in range(cfg.body.n_segments)] + ["plate"]


def geometry_meta(cfg: TwinConfig) -> dict[str, object]:
    """Geometry for 3D views (what ``twin.viz`` draws)."""
    b = cfg.body
    return {
        "disk_radius_m": b.outer_diameter_m / 2,
        "segment_length_m": b.length_m / b.n_segments,
        "chamber_radius_m": b.chamber_radius_m,
        "chamber_azimuth_rad": [i * CHAMBER_SPACING_RAD for i in range(N_CHAMBERS)],
        "plate_radius_m": b.outer_diameter_m / 2,
        "plate_thickness_m": b.plate_thickness_m,
        "n_disks": b.n_segments,
        "supply_pressure_pa": cfg.pneumatics.supply_pressure_pa,
    }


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


def fastest_mode_hz(body: BodyConfig) -> float:
    """Highest natural frequency [Hz] of the undamped chain (``mode_frequencies_hz``)."""
    return max(mode_frequencies_hz(body))
