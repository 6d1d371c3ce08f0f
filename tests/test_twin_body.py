"""The body model against independent references: large bends, elastica, stability, asymmetry."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from twin.physics.body import BodyProperties, build_mjcf, fastest_mode_hz
from twin.physics.config import (
    PRESETS,
    STABILITY_MARGIN,
    BodyConfig,
    ConfigError,
    SimConfig,
    TwinConfig,
    stable_step_limit_s,
)
from twin.physics.elastica import ElasticaSpec, tip_angle_rad
from twin.physics.report import chamber_moment_nm, elastica_spec, static_tilt_rad

NO_GRAVITY = SimConfig(gravity=False)


def _ml_over_ei_per_pa(b: BodyConfig) -> float:
    """p A r L / EI per pascal, from the geometry by hand (six holes, parallel axis theorem)."""
    a_ch = math.pi * b.chamber_diameter_m**2 / 4
    i_sec = (
        math.pi * b.outer_diameter_m**4 / 64
        - 6 * math.pi * b.chamber_diameter_m**4 / 64
        - a_ch * 3 * b.chamber_radius_m**2  # sum of (r sin 60 i)^2 over six chambers = 3 r^2
    )
    return a_ch * b.chamber_radius_m * b.length_m / (b.youngs_modulus_pa * i_sec)


@pytest.mark.parametrize("chamber", [0, 1])
@pytest.mark.parametrize("angle_deg", [1, 5, 20, 35, 40, 55])
def test_tip_angle_per_kpa_is_m_l_over_ei_at_any_bend(angle_deg, chamber):
    # gravity off, a chamber's pressure is a uniform moment p A r: the elastica is a circular arc
    # of angle p A r L / EI at any size (the old chord tendons fell 5.4% short at 35 deg)
    cfg = TwinConfig(sim=NO_GRAVITY)
    per_pa = _ml_over_ei_per_pa(cfg.body)
    pressure = math.radians(angle_deg) / per_pa
    angle, direction = static_tilt_rad(cfg, chamber, pressure)
    assert angle == pytest.approx(math.radians(angle_deg), rel=0.01)
    # in the chamber's plane, away from it (a Cardan pair's out-of-plane residual is < 0.2 deg)
    away = math.radians(60 * chamber + 180)
    assert abs(math.remainder(direction - away, 2 * math.pi)) < math.radians(0.25)


def test_the_large_bend_check_fails_the_chord_tendon_model():
    # the same check on the previous ball-joint, spatial-tendon model: it can fail
    cfg = TwinConfig(sim=NO_GRAVITY)
    pressure = math.radians(35) / _ml_over_ei_per_pa(cfg.body)
    angle, _ = static_tilt_rad(cfg, 0, pressure, legacy=True)
    assert angle / math.radians(35) - 1 < -0.03


def test_elastica_without_gravity_is_the_circular_arc():
    spec = ElasticaSpec(length_m=0.1, ei_nm2=3.7e-3, mass_per_length_kg_m=0.7, tip_mass_kg=0.01,
                        tip_offset_m=0.002, gravity_m_s2=0.0)  # fmt: skip
    for m0 in (1e-4, 1e-3, 2e-3):
        assert tip_angle_rad(spec, m0) == pytest.approx(m0 * 0.1 / 3.7e-3, rel=1e-10)


def test_elastica_small_moment_is_the_beam_column_with_a_tip_load():
    # weightless column, point tip mass: EI theta'' = -P theta, theta(L) = M tan(kL) / (EI k)
    spec = ElasticaSpec(length_m=0.1, ei_nm2=3.7e-3, tip_mass_kg=0.05)
    k = math.sqrt(0.05 * 9.81 / 3.7e-3)
    m0 = 1e-6
    assert tip_angle_rad(spec, m0) == pytest.approx(m0 * math.tan(k * 0.1) / (3.7e-3 * k), rel=1e-6)
    assert tip_angle_rad(spec, -m0) == pytest.approx(-tip_angle_rad(spec, m0), rel=1e-12)


@pytest.mark.parametrize("pressure_pa", [10e3, 35e3])
def test_upright_static_bend_converges_to_the_elastica_with_weight(pressure_pa):
    # the chain lumps the weight per segment: a discretisation error of O(l^2), 0.7% at 5
    # segments; it shrinks about four times per halving of l
    errors = []
    for n in (5, 10):
        cfg = TwinConfig(body=BodyConfig(n_segments=n))
        ref = tip_angle_rad(elastica_spec(cfg), chamber_moment_nm(cfg, pressure_pa))
        angle, _ = static_tilt_rad(cfg, 0, pressure_pa)
        errors.append(abs(angle / ref - 1))
    assert errors[0] < 0.01 and errors[1] < 0.003, errors
    assert errors[0] / errors[1] > 3.0


def test_chain_has_no_twist_freedom():
    m = mujoco.MjModel.from_xml_string(build_mjcf(TwinConfig()))
    hinges = m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
    assert hinges.all() and m.nv == 2 * TwinConfig().body.n_segments
    np.testing.assert_allclose(m.jnt_axis[:, 2], 0.0, rtol=0, atol=0)


def test_chamber_tendon_length_is_the_elongation_of_a_bent_arc():
    # a uniform bend of phi per joint about the y axis: chamber 0 (at +x) shortens by r * n phi,
    # chamber 3 (at -x) lengthens by as much; zero when straight
    cfg = TwinConfig()
    m = mujoco.MjModel.from_xml_string(build_mjcf(cfg))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.ten_length, 0.0, rtol=0, atol=0)
    phi = 0.2
    for j in range(cfg.body.n_segments):
        d.qpos[m.joint(f"bend{j}_2").qposadr[0]] = phi
    mujoco.mj_forward(m, d)
    r, n = cfg.body.chamber_radius_m, cfg.body.n_segments
    assert d.ten_length[0] == pytest.approx(-r * n * phi, rel=1e-12)
    assert d.ten_length[3] == pytest.approx(r * n * phi, rel=1e-12)


def _runs_stably(n: int, dt: float) -> bool:
    m = mujoco.MjModel.from_xml_string(build_mjcf(TwinConfig(body=BodyConfig(n_segments=n))))
    m.opt.timestep = dt
    m.dof_damping[:] = 0.0
    d = mujoco.MjData(m)
    d.qvel[:] = 1e-3 * np.random.default_rng(0).standard_normal(m.nv)
    v0 = np.linalg.norm(d.qvel)
    mujoco.mj_step(m, d, nstep=3000)
    diverged = d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0  # MuJoCo resets then
    return not diverged and bool(np.linalg.norm(d.qvel) < 100 * v0)


def test_stability_bound_matches_the_simulated_limit():
    # semi-implicit Euler (stiffness explicit) is stable for omega_max h < 2
    n = 10
    h_star = 2.0 / (2 * math.pi * fastest_mode_hz(BodyConfig(n_segments=n)))
    assert _runs_stably(n, 0.97 * h_star)
    assert not _runs_stably(n, 1.03 * h_star)


def _rk4_runs_stably(dt: float) -> bool:
    """The default body under MuJoCo's RK4 with its own damping (explicit in RK4)."""
    m = mujoco.MjModel.from_xml_string(build_mjcf(TwinConfig()))
    m.opt.timestep = dt
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    d = mujoco.MjData(m)
    d.qvel[:] = 1e-3 * np.random.default_rng(0).standard_normal(m.nv)
    v0 = np.linalg.norm(d.qvel)
    mujoco.mj_step(m, d, nstep=3000)
    diverged = d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0
    return not diverged and bool(np.linalg.norm(d.qvel) < 10 * v0)


def test_rk4_limit_counts_the_explicit_damping_and_matches_the_simulated_limit():
    # RK4 takes the stiffness-proportional damping explicitly: its stiff, overdamped modes set
    # a limit far below the undamped 2 sqrt(2) / omega_max, found from the modal eigenvalues
    body = BodyConfig()
    h_star = stable_step_limit_s(body, "RK4") / STABILITY_MARGIN
    undamped = 2 * math.sqrt(2) / (2 * math.pi * fastest_mode_hz(body))
    assert h_star < 0.5 * undamped
    assert _rk4_runs_stably(0.95 * h_star)
    assert not _rk4_runs_stably(1.05 * h_star)
    with pytest.raises(ConfigError, match=r"allowed: <= .* with RK4"):
        TwinConfig(sim=SimConfig(integrator="RK4"))  # the default 1 ms step


def test_config_refuses_a_step_above_the_stability_limit_in_one_line():
    with pytest.raises(ConfigError) as exc:
        TwinConfig(body=BodyConfig(n_segments=20))
    msg = str(exc.value)
    limit = stable_step_limit_s(BodyConfig(n_segments=20), "implicitfast")
    assert "\n" not in msg
    assert msg.startswith("sim.physics_dt_s = 0.001 s; allowed: <= ")
    assert f"<= {limit:.3g} s for 20 segments" in msg and "Hz" in msg
    TwinConfig(body=BodyConfig(n_segments=20), sim=SimConfig(physics_dt_s=0.0005))


def test_presets_and_defaults_are_within_the_limit():
    for cfg in PRESETS.values():
        assert cfg.sim.physics_dt_s <= stable_step_limit_s(cfg.body, cfg.sim.integrator)


def test_zero_deviations_give_the_symmetric_model_byte_for_byte():
    zero = BodyConfig(chamber_area_deviation=[0.0] * 6, chamber_radius_deviation=(0, 0, 0, 0, 0, 0),
                      wall_stiffness_deviation=(0.0,) * 6)  # fmt: skip
    assert build_mjcf(TwinConfig(body=zero)) == build_mjcf(TwinConfig())
    # the general (asymmetric) path agrees with the symmetric one as the deviations vanish
    tiny = BodyProperties.of(BodyConfig(wall_stiffness_deviation=(1e-9, 0, 0, 0, 0, 0)))
    sym = BodyProperties.of(BodyConfig())
    np.testing.assert_allclose(tiny.bending.ei_nm2, sym.bending.ei_nm2, rtol=1e-8)
    np.testing.assert_allclose(tiny.bending.neutral_axis_m, 0.0, rtol=0, atol=1e-10)


def _section_by_quadrature(b: BodyConfig, nr: int = 1200, nt: int = 2160):
    """Neutral axis and bending stiffness of the section on a polar grid (midpoint rule)."""
    big_r = b.outer_diameter_m / 2
    r = (np.arange(nr) + 0.5) * big_r / nr
    t = (np.arange(nt) + 0.5) * 2 * math.pi / nt
    rr, tt = np.meshgrid(r, t, indexing="ij")
    x, y = rr * np.cos(tt), rr * np.sin(tt)
    da = rr * (big_r / nr) * (2 * math.pi / nt)
    sector = np.floor(((tt + math.pi / 6) % (2 * math.pi)) / (math.pi / 3)).astype(int)
    e = b.youngs_modulus_pa * (1 + np.asarray(b.wall_stiffness_deviation))[sector]
    solid = np.ones_like(x, dtype=bool)
    for i in range(6):
        a = math.radians(60 * i)
        rc = b.chamber_radius_m * (1 + b.chamber_radius_deviation[i])
        rho = b.chamber_diameter_m / 2 * math.sqrt(1 + b.chamber_area_deviation[i])
        solid &= (x - rc * math.cos(a)) ** 2 + (y - rc * math.sin(a)) ** 2 > rho**2
    w = e * da * solid
    cx, cy = (w * x).sum() / w.sum(), (w * y).sum() / w.sum()
    dx, dy = x - cx, y - cy
    k = np.array([[(w * dy * dy).sum(), -(w * dx * dy).sum()],
                  [-(w * dx * dy).sum(), (w * dx * dx).sum()]])  # fmt: skip
    return np.array([cx, cy]), k


def test_manufacturing_deviations_bend_a_single_chamber_out_of_its_plane():
    b = BodyConfig(
        chamber_area_deviation=(0, 0, 0.1, 0, 0, 0),
        chamber_radius_deviation=(0.05, 0, 0, 0, 0, 0),
        wall_stiffness_deviation=(0, 0.3, 0, 0, 0, 0),
    )
    props = BodyProperties.of(b)
    a_nom = math.pi * b.chamber_diameter_m**2 / 4
    np.testing.assert_allclose(props.chamber_areas_m2, a_nom * np.array([1, 1, 1.1, 1, 1, 1]),
                               rtol=1e-12)  # fmt: skip
    # independent expectation: section by quadrature, the chamber's force p A0 at its centre,
    # rotation per length kappa = K^-1 tau, tip tilt L kappa (small bend)
    c, k = _section_by_quadrature(b)
    p = 1e3
    d0 = np.array([b.chamber_radius_m * 1.05, 0.0]) - c
    tau = p * a_nom * np.array([d0[1], -d0[0]])
    theta = b.length_m * np.linalg.solve(k, tau)
    exp_angle = math.hypot(*theta)
    exp_dir = math.atan2(-theta[0], theta[1])  # the z axis leans toward (theta_y, -theta_x)
    angle, direction = static_tilt_rad(TwinConfig(body=b, sim=NO_GRAVITY), 0, p)
    off_plane = math.remainder(direction - math.pi, 2 * math.pi)
    # the stiffer wall at +60 deg and the neutral axis it pulls toward itself turn the bend
    # from 180 deg toward smaller azimuths by about 4 deg
    assert math.degrees(off_plane) == pytest.approx(math.degrees(exp_dir - math.pi), abs=0.05)
    assert -6.0 < math.degrees(off_plane) < -2.0
    assert angle == pytest.approx(exp_angle, rel=2e-3)


@pytest.mark.parametrize(
    "body",
    [
        BodyConfig(),
        BodyConfig(n_segments=10),
        BodyConfig(n_segments=20),
        BodyConfig(n_segments=7, shear=True),
        BodyConfig(plate_mass_kg=0.0),
    ],
    ids=["n5", "n10", "n20", "n7-shear", "no-plate"],
)
def test_chain_mass_matrix_is_mujocos(body):
    """The numpy mass matrix the config's step check uses equals MuJoCo's mj_fullM at qpos0
    (one bending plane: hinges about the first principal axis, the slides that plane moves)."""
    from twin.physics.body import chain_mass_stiffness

    cfg = TwinConfig(body=body, sim=SimConfig(physics_dt_s=1e-4))
    m = mujoco.MjModel.from_xml_string(build_mjcf(cfg))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    n = body.n_segments
    # hinge 1 turns about +x, moving the body toward -y: pair it with the y slides, sign flipped
    hinge = [m.joint(f"bend{j}_1").dofadr[0] for j in range(n)]
    slides = [m.joint(f"shear{j}_y").dofadr[0] for j in range(n)] if body.shear else []
    dofs = hinge + slides
    sign = np.diag([1.0] * n + [-1.0] * len(slides))
    full = sign @ full[np.ix_(dofs, dofs)] @ sign
    mass_m, k = chain_mass_stiffness(body)
    np.testing.assert_allclose(mass_m, full, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(
        np.diag(k)[:n], m.jnt_stiffness[[m.joint(f"bend{j}_1").id for j in range(n)]], rtol=1e-9
    )
