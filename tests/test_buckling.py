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
