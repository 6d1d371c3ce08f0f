"""``twin model``: the model's derived properties beside the beam-theory references."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import mujoco
import numpy as np

from twin.physics.beam import (
    BeamSpec,
    column_buckling_factor,
    euler_bernoulli_tip_mass_f1_hz,
    natural_frequencies_hz,
)
from twin.physics.body import BodyProperties, buckling_factor, build_mjcf
from twin.physics.config import ConfigError, TwinConfig
from twin.physics.elastica import ElasticaSpec, tip_angle_rad
from twin.physics.sensor import tilt_from_quat
from twin.plant import PlantError


def beam_spec(
    cfg: TwinConfig, *, rotary: bool = True, shear: bool | None = None, gravity: bool = False
) -> BeamSpec:
    """The continuum reference for ``cfg``: plate as a rigid tip body."""
    b = cfg.body
    p = BodyProperties.of(b)
    r = b.outer_diameter_m / 2
    mp, tp = b.plate_mass_kg, b.plate_thickness_m
    use_shear = b.shear if shear is None else shear
    return BeamSpec(
        length_m=b.length_m,
        ei_nm2=p.bending_stiffness_nm2,
        rho_a_kg_m=b.density_kg_m3 * p.section.area_m2,
        rho_i_kg_m=b.density_kg_m3 * p.section.second_moment_m4 if rotary else 0.0,
        kga_n=p.shear_stiffness_n if use_shear else math.inf,
        tip_mass_kg=mp,
        tip_inertia_kg_m2=mp * (3 * r**2 + tp**2) / 12 if rotary else 0.0,
        tip_offset_m=tp / 2 if rotary else 0.0,
        gravity_m_s2=9.81 if gravity else 0.0,
    )


def mujoco_frequencies_hz(cfg: TwinConfig, *, gravity: bool, count: int = 2) -> list[float]:
    """Bending natural frequencies [Hz] of the MuJoCo model linearised about the straight pose.

    Damping is removed for the linearisation; ``mjd_transitionFD`` gives the discrete transition
    matrix over one physics step, whose eigenvalues z give s = log(z) / dt. Bending modes come in
    degenerate pairs (two bending planes); one of each pair is reported.
    """
    c = replace(cfg, sim=replace(cfg.sim, gravity=gravity))
    m = mujoco.MjModel.from_xml_string(build_mjcf(c))
    m.dof_damping[:] = 0.0
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    nv = m.nv
    a = np.zeros((2 * nv, 2 * nv))
    mujoco.mjd_transitionFD(m, d, 1e-6, True, a, None, None, None)
    z = np.linalg.eigvals(a)
    s = np.log(z.astype(complex)) / m.opt.timestep
    freqs = np.sort(np.abs(s.imag[s.imag > 1e-6])) / (2 * math.pi)
    # bending modes come in degenerate pairs (the two bending planes of the symmetric section):
    # keep values that appear twice (the legacy ball-joint model also has unpaired torsion modes)
    if not cfg.body.symmetric:
        # manufacturing deviations split each pair (two principal planes): the lower of each
        return [float(f) for f in freqs[0::2][:count]]
    out: list[float] = []
    i = 0
    while i < freqs.size - 1 and len(out) < count:
        if abs(freqs[i + 1] - freqs[i]) <= 1e-6 * freqs[i]:
            out.append(float(freqs[i]))
            i += 2
        else:
            i += 1
    return out


def static_tilt_rad(
    cfg: TwinConfig, chamber: int, pressure_pa: float, *, legacy: bool = False
) -> tuple[float, float]:
    """(tip angle [rad], direction [rad]) at rest with ``pressure_pa`` gauge in one chamber.

    Relaxation first (strong stiffness-proportional damping, beta = 0.2 s, every mode overdamped,
    2 s of simulated time), then Newton's method on the equilibrium qacc(q) = 0 with a
    finite-difference Jacobian (every joint is a scalar hinge or slide, so qpos and qvel share
    coordinates): relaxation alone slows down as gravity takes the stiffness away (a body near
    buckling creeps for minutes). The rest is checked to be stable (the tangent stiffness
    positive definite), else refused. The supply limit on ctrl is lifted so that bends beyond
    what the pump reaches can be checked too.
    """
    m = mujoco.MjModel.from_xml_string(build_mjcf(cfg, legacy=legacy))
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CLAMPCTRL
    d = mujoco.MjData(m)
    m.dof_damping[:] = m.jnt_stiffness[m.dof_jntid] * 0.2
    d.ctrl[chamber] = pressure_pa
    mujoco.mj_step(m, d, nstep=round(2.0 / m.opt.timestep))
    if m.nq == m.nv:
        _newton_rest(m, d)
    else:  # the legacy ball-joint model: relaxation only
        mujoco.mj_step(m, d, nstep=round(2.0 / m.opt.timestep))
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    residual = float(np.abs(d.qacc).max())
    if not residual < 1e-5:
        raise PlantError(
            f"static solve did not settle (max |qacc| {residual:.3g}) at {pressure_pa / 1e3:g} kPa"
            f" in chamber {chamber}; allowed: a body that comes to rest (check damping, stiffness"
            " and the buckling margin in `twin model`)"
        )
    adr = m.sensor("imu_quat").adr[0]
    return tilt_from_quat(d.sensordata[adr : adr + 4])


def _qacc(m: mujoco.MjModel, d: mujoco.MjData, q: np.ndarray) -> np.ndarray:
    d.qpos[:] = q
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    return d.qacc.copy()


def _newton_rest(m: mujoco.MjModel, d: mujoco.MjData, iterations: int = 30) -> None:
    """Newton on qacc(q) = 0 from ``d``'s pose (backtracking on |qacc|); ``d`` left at rest."""
    q = d.qpos.copy()
    a = _qacc(m, d, q)
    jac = np.zeros((m.nv, m.nv))
    for _ in range(iterations):
        if np.abs(a).max() < 1e-12:
            break
        for i in range(m.nv):
            h = 1e-7 * max(1.0, abs(q[i]))
            dq = q.copy()
            dq[i] += h
            jac[:, i] = (_qacc(m, d, dq) - a) / h
        try:
            step = np.linalg.solve(jac, -a)
        except np.linalg.LinAlgError:
            break
        for t in (1.0, 0.5, 0.25, 0.125, 0.0625):
            a_new = _qacc(m, d, q + t * step)
            if np.linalg.norm(a_new) < np.linalg.norm(a):
                q, a = q + t * step, a_new
                break
        else:
            break
    _qacc(m, d, q)
    # stable rest: -d qacc/d q = M^-1 K_tangent has eigenvalues with positive real parts
    if np.any(np.linalg.eigvals(-jac).real <= 0):
        raise PlantError(
            "static solve found no stable rest (the tangent stiffness is not positive: the body"
            " buckles here); allowed: a body with a buckling margin > 1 at this pressure"
        )


def static_bend_per_kpa_deg(cfg: TwinConfig, pressure_pa: float = 1e3) -> float:
    """Tip rotation [deg] per kPa in one chamber, gravity off."""
    c = replace(cfg, sim=replace(cfg.sim, gravity=False))
    return math.degrees(static_tilt_rad(c, 0, pressure_pa)[0]) / (pressure_pa / 1e3)


def elastica_spec(cfg: TwinConfig) -> ElasticaSpec:
    """The large-deflection reference for ``cfg``: body weight, plate as a rigid tip body."""
    b = cfg.body
    p = BodyProperties.of(b)
    g = 9.81 if cfg.sim.gravity else 0.0
    return ElasticaSpec(
        length_m=b.length_m,
        ei_nm2=p.bending_stiffness_nm2,
        mass_per_length_kg_m=p.body_mass_kg / b.length_m,
        tip_mass_kg=b.plate_mass_kg,
        tip_offset_m=b.plate_thickness_m / 2,
        gravity_m_s2=g,
    )


def chamber_moment_nm(cfg: TwinConfig, pressure_pa: float) -> float:
    """The uniform internal moment p A r [N m] of one pressurised chamber (nominal section)."""
    b = cfg.body
    return pressure_pa * BodyProperties.of(b).section.chamber_area_m2 * b.chamber_radius_m


def model_report(cfg: TwinConfig) -> dict[str, Any]:
    """Derived properties, frequencies and static bend, with their references (JSON-able)."""
    b = cfg.body
    p = BodyProperties.of(b)
    ref_eb = euler_bernoulli_tip_mass_f1_hz(
        b.length_m, p.bending_stiffness_nm2, b.density_kg_m3 * p.section.area_m2, b.plate_mass_kg
    )
    rayleigh = natural_frequencies_hz(beam_spec(cfg, rotary=True, shear=False), count=2)
    timo = natural_frequencies_hz(beam_spec(cfg, rotary=True, shear=True), count=2)
    ref_same = timo if b.shear else rayleigh
    ref_grav = natural_frequencies_hz(beam_spec(cfg, gravity=True), count=1)
    mj = mujoco_frequencies_hz(cfg, gravity=False)
    mj_g = mujoco_frequencies_hz(cfg, gravity=True, count=1)
    if not mj:
        raise ConfigError(
            "the linearised MuJoCo model has no bending mode with these body parameters;"
            " allowed: a config whose body oscillates (check stiffness, masses and damping)"
        )
    bend = static_bend_per_kpa_deg(cfg)
    bend_ref = math.degrees(p.bend_per_pa_rad) * 1e3
    p_act = cfg.experiment.actuation_pressure_pa
    upright = replace(cfg, sim=replace(cfg.sim, gravity=True))
    held = math.degrees(static_tilt_rad(upright, 0, p_act)[0])
    held_ref = math.degrees(tip_angle_rad(elastica_spec(upright), chamber_moment_nm(cfg, p_act)))
    return {
        "preset": cfg.name,
        "n_segments": b.n_segments,
        "shear_flexibility": b.shear,
        "mass_body_kg": p.body_mass_kg,
        "mass_plate_kg": b.plate_mass_kg,
        "mass_total_kg": p.total_mass_kg,
        "section_area_m2": p.section.area_m2,
        "second_moment_m4": p.section.second_moment_m4,
        "ei_nm2": p.bending_stiffness_nm2,
        "kga_n": p.shear_stiffness_n,
        "joint_stiffness_nm_rad": p.joint_stiffness_nm_rad,
        "joint_damping_nms_rad": p.joint_damping_nms_rad,
        "f1_mujoco_hz": mj[0],
        "f2_mujoco_hz": mj[1] if len(mj) > 1 else None,
        "f1_reference_hz": ref_same[0],
        "f2_reference_hz": ref_same[1] if len(ref_same) > 1 else None,
        "f1_reference_kind": "Timoshenko" if b.shear else "Rayleigh",
        "f1_error_pct": 100.0 * (mj[0] / ref_same[0] - 1.0),
        "f1_euler_bernoulli_hz": ref_eb,
        "f1_rayleigh_hz": rayleigh[0],
        "f1_timoshenko_hz": timo[0],
        "f1_gravity_mujoco_hz": mj_g[0] if mj_g else None,
        "f1_gravity_reference_hz": ref_grav[0] if ref_grav else None,
        "static_bend_deg_per_kpa": bend,
        "static_bend_reference_deg_per_kpa": bend_ref,
        "static_bend_error_pct": 100.0 * (bend / bend_ref - 1.0),
        "actuation_pressure_pa": p_act,
        "held_bend_gravity_deg": held,
        "held_bend_elastica_deg": held_ref,
        "held_bend_error_pct": 100.0 * (held / held_ref - 1.0),
        "buckling_margin": buckling_factor(b),
        "buckling_margin_reference": column_buckling_factor(
            b.length_m,
            min(p.bending.ei_nm2),
            p.body_mass_kg / b.length_m * 9.81,
            b.plate_mass_kg * 9.81,
        ),
    }


def format_model_report(r: dict[str, Any]) -> str:
    def row(
        label: str, value: float | None, unit: str, ref: float | None = None, refname: str = ""
    ) -> str:
        if value is None:
            return f"  {label:<34} n/a"
        s = f"  {label:<34} {value:>12.5g} {unit:<8}"
        if ref is not None:
            s += f" reference {ref:.5g} {unit} ({refname}), error {100 * (value / ref - 1):+.2f}%"
        return s

    lines = [
        f"softtwin model: preset {r['preset']!r}, {r['n_segments']} segments,"
        f" shear flexibility {'on' if r['shear_flexibility'] else 'off'}",
        row("mass, body above clamp", r["mass_body_kg"], "kg"),
        row("mass, top plate", r["mass_plate_kg"], "kg"),
        row("mass, total", r["mass_total_kg"], "kg"),
        row("second moment of area I", r["second_moment_m4"], "m^4"),
        row("bending stiffness EI", r["ei_nm2"], "N m^2"),
        row("joint stiffness EI/l", r["joint_stiffness_nm_rad"], "N m/rad"),
        row(
            "f1, no gravity (MuJoCo)",
            r["f1_mujoco_hz"],
            "Hz",
            r["f1_reference_hz"],
            r["f1_reference_kind"],
        ),
        row(
            "f2, no gravity (MuJoCo)",
            r["f2_mujoco_hz"],
            "Hz",
            r["f2_reference_hz"],
            r["f1_reference_kind"],
        ),
        row("f1, Euler-Bernoulli + tip mass", r["f1_euler_bernoulli_hz"], "Hz"),
        row("f1, Timoshenko (shear)", r["f1_timoshenko_hz"], "Hz"),
        row(
            "f1, upright with gravity (MuJoCo)",
            r["f1_gravity_mujoco_hz"],
            "Hz",
            r["f1_gravity_reference_hz"],
            f"{r['f1_reference_kind']} column",
        ),
        row(
            "static bend per kPa, one chamber",
            r["static_bend_deg_per_kpa"],
            "deg/kPa",
            r["static_bend_reference_deg_per_kpa"],
            "M L / EI",
        ),
        row(
            "buckling margin (x gravity to buckle)",
            r["buckling_margin"],
            "-",
            r["buckling_margin_reference"],
            "clamped column, Greenhill + tip weight",
        ),
        row(
            f"held bend at {r['actuation_pressure_pa'] / 1e3:g} kPa, upright",
            r["held_bend_gravity_deg"],
            "deg",
            r["held_bend_elastica_deg"],
            "elastica with weight",
        ),
    ]
    margin = r["buckling_margin"]
    if margin < 1.5:
        lines.append(
            f"  near buckling: gravity amplifies any bend {1 / (1 - 1 / margin):.1f} x"
            " (1 / (1 - 1 / margin)); a stiffer, shorter or lighter body stands firmer"
        )
    return "\n".join(lines)
