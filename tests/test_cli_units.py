"""Every kPa/deg flag of the config converts to SI by the right factor, generated from the config.

The expected factors are written here from the units (1 kPa = 1e3 Pa; a quantity per pascal is 1e3
times smaller per kilopascal; 1 deg = pi/180 rad), not taken from the converter under test.
"""

from __future__ import annotations

import math
from dataclasses import fields

import pytest

from twin.cli.config import config_from_args
from twin.cli.main import build_parser, main
from twin.physics.config import SECTIONS


def _expected_factor(unit: str) -> float:
    if unit == "Pa":
        return 1e3
    if unit.endswith("/Pa") or unit.endswith(" Pa)"):
        return 1e-3  # m^3/(s kPa) -> m^3/(s Pa): divide
    if unit == "rad":
        return math.pi / 180.0
    raise AssertionError(f"no unit variant expected for [{unit}]")


UNIT_FIELDS = [
    (section, f.name, f.metadata["unit"], f.default)
    for section, cls in SECTIONS.items()
    for f in fields(cls)
    if f.name.endswith(("_pa", "_rad"))
]


def test_every_pascal_and_radian_field_is_covered():
    names = {n for _, n, _, _ in UNIT_FIELDS}
    assert {"youngs_modulus_pa", "inflate_conductance_m3_s_pa", "bias_rad"} <= names


@pytest.mark.parametrize(("section", "name", "unit", "default"), UNIT_FIELDS)
def test_edge_flag_converts_to_si(section, name, unit, default):
    factor = _expected_factor(unit)
    si = 0.9 * default if default else 1e-6 * factor  # in range: near the default, or small
    edge_value = si / factor
    base = name[: -len("_pa")] + "_kpa" if name.endswith("_pa") else name[: -len("_rad")] + "_deg"
    flag = "--" + base.replace("_", "-")
    args = build_parser().parse_args(["model", flag, repr(edge_value)])
    cfg = config_from_args(args)
    assert getattr(getattr(cfg, section), name) == pytest.approx(si, rel=1e-12, abs=0.0)


def test_conductance_example_from_the_issue():
    args = build_parser().parse_args(["model", "--inflate-conductance-m3-s-kpa", "4e-6"])
    assert config_from_args(args).pneumatics.inflate_conductance_m3_s_pa == pytest.approx(
        4e-9, rel=1e-12
    )


def test_help_config_names_the_per_kpa_unit(capsys):
    assert main(["model", "--help-config"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if "--inflate-conductance-m3-s-kpa" in x)
    assert "[m^3/(s kPa)]" in line


def test_both_unit_variants_of_one_field_are_refused(capsys):
    rc = main(["model", "--youngs-modulus-pa", "1e6", "--youngs-modulus-kpa", "1000"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1
    assert "--youngs-modulus-pa" in err and "--youngs-modulus-kpa" in err
