"""The buckling margin: the column's closed form against textbook numbers, the twin's chain
against the closed form, and the config refusing a body that cannot stand."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from twin.physics.beam import column_buckling_factor
from twin.physics.body import BodyProperties, buckling_factor
from twin.physics.config import ConfigError, TwinConfig, preset


def test_closed_form_gives_greenhill_and_euler_in_the_limits() -> None:
    # Greenhill (1881): a clamped column buckles under its own weight at q L^3 / EI = 7.837
    # (first zero of J_{-1/3}); Euler: a tip load at P = pi^2 EI / (4 L^2)
    assert column_buckling_factor(1.0, 1.0, 7.8373, 0.0) == pytest.approx(1.0, rel=1e-4)
    assert column_buckling_factor(2.0, 3.0, 0.0, 1.0) == pytest.approx(
        math.pi**2 * 3.0 / 16.0, rel=1e-12
    )
    # both loads: between Dunkerley's lower bound and the smaller of the two alone
    lam = column_buckling_factor(1.0, 1.0, 4.0, 1.0)
    lam_q, lam_p = 7.8373 / 4.0, math.pi**2 / 4.0
    assert 1.0 / (1.0 / lam_q + 1.0 / lam_p) < lam < min(lam_q, lam_p)


def _reference(body) -> float:
    p = BodyProperties.of(body)
    q = p.body_mass_kg / body.length_m * 9.81
    return column_buckling_factor(
        body.length_m, min(p.bending.ei_nm2), q, body.plate_mass_kg * 9.81
    )


@pytest.mark.parametrize("plate_kg", [0.0, 0.01, 0.05])
def test_twin_chain_converges_to_the_column(plate_kg: float) -> None:
    # a thin plate (its centre 0.05 mm above the top: the closed form's tip weight is at the end)
    body = replace(preset("paper").body, plate_mass_kg=plate_kg, plate_thickness_m=1e-4)
    errors = []
    for n in (10, 40):
        chain = buckling_factor(replace(body, n_segments=n))
        errors.append(abs(chain / _reference(body) - 1.0))
    assert errors[1] < 0.01
    assert errors[1] < errors[0]  # converges with the segment count


def test_config_refuses_a_body_that_buckles_and_allows_it_without_gravity() -> None:
    paper = preset("paper")
    body = replace(paper.body, length_m=0.14, outer_diameter_m=0.03, youngs_modulus_pa=90e3,
                   chamber_radius_m=0.0095)  # fmt: skip
    assert buckling_factor(body) < 1.0  # the 5-segment twin of this body cannot stand
    with pytest.raises(ConfigError) as info:
        TwinConfig(body=body)
    assert "buckles" in str(info.value) and "body.youngs_modulus_pa" in info.value.keys
    TwinConfig(body=body, sim=replace(paper.sim, gravity=False))  # lying flat it is a body
    assert buckling_factor(paper.body) == pytest.approx(_reference(paper.body), rel=0.05)


NEAR = {"length_m": 0.14, "outer_diameter_m": 0.03, "chamber_radius_m": 0.0095}


@pytest.mark.parametrize(("e_pa", "held_pa"), [(95e3, 10e3), (110e3, 5e3)])
def test_reset_of_a_body_near_buckling_is_its_rest(e_pa: float, held_pa: float) -> None:
    from twin.physics.report import static_tilt_rad
    from twin.physics.twin_plant import TwinPlant
    from twin.plant import Command, InitialState

    paper = preset("paper")
    cfg = replace(paper, body=replace(paper.body, youngs_modulus_pa=e_pa, **NEAR))
    assert 1.0 < buckling_factor(cfg.body) < 1.25  # near buckling
    plant = TwinPlant(cfg)
    reset = plant.reset(InitialState.chamber_held(0, held_pa)).angle_rad
    plant.write(Command.valves([2] * 6))  # sealed: a body at rest stays where it is
    for _ in range(250):
        plant.advance()
    assert math.degrees(abs(plant.read().angle_rad - reset)) < 0.02  # it crept 2-3 deg before
    rest = static_tilt_rad(cfg, 0, held_pa)[0]  # Newton on the equilibrium, another solver
    assert math.degrees(abs(reset - rest)) < 0.05


def test_a_rest_bent_past_90_deg_is_refused_in_one_line() -> None:
    from twin.physics.twin_plant import TwinPlant
    from twin.plant import InitialState, PlantError

    paper = preset("paper")
    cfg = replace(paper, body=replace(paper.body, youngs_modulus_pa=95e3, **NEAR))
    with pytest.raises(PlantError, match=r"rests bent \d+ deg \(buckling margin 1\.0"):
        TwinPlant(cfg).reset(InitialState.chamber_held(0, 33e3))


def test_twin_model_reports_the_margin_beside_the_closed_form(capsys) -> None:
    from twin.cli.main import main

    assert main(["model", "--length-m", "0.12", "--n-segments", "10", "--shear", "true"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if "buckling margin" in x)
    assert "Greenhill" in line
