"""The beam references against closed forms, and the MuJoCo chain against the references."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from twin.physics.beam import BeamSpec, euler_bernoulli_tip_mass_f1_hz, natural_frequencies_hz
from twin.physics.body import BodyProperties, Section
from twin.physics.config import BodyConfig, SimConfig, TwinConfig
from twin.physics.report import beam_spec, mujoco_frequencies_hz, static_bend_per_kpa_deg


def test_section_second_moment_against_hand_computation():
    b = BodyConfig(outer_diameter_m=0.04, chamber_diameter_m=0.01, chamber_radius_m=0.012)
    s = Section.of(b)
    a_hole = math.pi * 0.01**2 / 4
    # each hole about a diameter through the body axis: own I plus A y^2 at y = r sin(60 i)
    i_holes = sum(
        math.pi * 0.01**4 / 64 + a_hole * (0.012 * math.sin(math.radians(60 * i))) ** 2
        for i in range(6)
    )
    assert s.second_moment_m4 == pytest.approx(math.pi * 0.04**4 / 64 - i_holes, rel=1e-12)
    assert s.area_m2 == pytest.approx(math.pi * 0.04**2 / 4 - 6 * a_hole, rel=1e-12)


@pytest.mark.parametrize("mu", [0.0, 0.2, 1.0, 5.0])
def test_transfer_matrix_matches_euler_bernoulli_closed_form(mu):
    spec = BeamSpec(length_m=0.1, ei_nm2=4e-3, rho_a_kg_m=0.7, tip_mass_kg=mu * 0.07)
    f = natural_frequencies_hz(spec, 1)[0]
    assert f == pytest.approx(euler_bernoulli_tip_mass_f1_hz(0.1, 4e-3, 0.7, mu * 0.07), rel=1e-10)


def test_no_tip_mass_second_mode_is_the_textbook_ratio():
    spec = BeamSpec(length_m=1.0, ei_nm2=1.0, rho_a_kg_m=1.0)
    f1, f2 = natural_frequencies_hz(spec, 2)
    assert f2 / f1 == pytest.approx((4.694091133 / 1.875104069) ** 2, rel=1e-8)


def test_rotary_inertia_shear_and_gravity_each_lower_f1():
    cfg = TwinConfig()
    eb = natural_frequencies_hz(beam_spec(cfg, rotary=False, shear=False), 1)[0]
    ray = natural_frequencies_hz(beam_spec(cfg, rotary=True, shear=False), 1)[0]
    timo = natural_frequencies_hz(beam_spec(cfg, rotary=True, shear=True), 1)[0]
    grav = natural_frequencies_hz(beam_spec(cfg, gravity=True), 1)[0]
    assert eb > ray > timo
    assert grav < ray
    # a stubby nearly incompressible body: shear costs several percent (issue: about 6%)
    assert 0.02 < 1 - timo / ray < 0.10


GEOMETRIES = {
    "paper": BodyConfig(),
    "slender": BodyConfig(
        length_m=0.2, outer_diameter_m=0.02, chamber_diameter_m=0.004, chamber_radius_m=0.006
    ),
    "stubby-heavy-plate": BodyConfig(
        length_m=0.06,
        outer_diameter_m=0.04,
        chamber_diameter_m=0.01,
        chamber_radius_m=0.013,
        plate_mass_kg=0.03,
    ),
    "stiff-no-plate": BodyConfig(youngs_modulus_pa=300e3, plate_mass_kg=0.0, density_kg_m3=1200),
}


@pytest.mark.parametrize("shear", [False, True], ids=["rayleigh", "timoshenko"])
@pytest.mark.parametrize("name", list(GEOMETRIES))
def test_f1_converges_to_the_beam_reference(name, shear):
    errors = []
    for n in (3, 5, 10):
        # a step well inside the stability limit of the stiffest geometry (the config checks it);
        # gravity off: the slender body could not stand under it (buckling margin 0.1)
        cfg = TwinConfig(
            body=replace(GEOMETRIES[name], n_segments=n, shear=shear),
            sim=SimConfig(physics_dt_s=2e-4, gravity=False),
        )
        f = mujoco_frequencies_hz(cfg, gravity=False, count=1)[0]
        ref = natural_frequencies_hz(beam_spec(cfg), 1)[0]
        errors.append(abs(f / ref - 1))
    assert errors[1] < 0.02 and errors[2] < 0.005, errors
    # second-order convergence: halving l cuts the error about four times
    assert errors[2] < errors[1] < errors[0]
    assert errors[1] / errors[2] > 3.0


def test_f1_with_gravity_matches_the_upright_column():
    cfg = TwinConfig(body=BodyConfig(n_segments=10))
    f = mujoco_frequencies_hz(cfg, gravity=True, count=1)[0]
    ref = natural_frequencies_hz(beam_spec(cfg, gravity=True), 1)[0]
    assert f == pytest.approx(ref, rel=0.005)


def test_static_bend_matches_moment_over_ei():
    cfg = TwinConfig()
    p = BodyProperties.of(cfg.body)
    ref_deg_per_kpa = math.degrees(p.bend_per_pa_rad) * 1e3
    assert static_bend_per_kpa_deg(cfg) == pytest.approx(ref_deg_per_kpa, rel=0.01)
