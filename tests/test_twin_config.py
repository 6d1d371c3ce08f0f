"""Config validation and the CLI's handling of bad input: one line, exit code 2, no traceback."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace

import pytest

from twin.physics.config import BodyConfig, ConfigError, SimConfig, TwinConfig, load_config, preset


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"length_m": -0.1}, r"body\.length_m = -0\.1 m; allowed: > 0 and <= 1 m"),
        ({"length_m": 0.0}, r"body\.length_m = 0 m; allowed: > 0"),
        ({"youngs_modulus_pa": 0.0}, r"body\.youngs_modulus_pa = 0 Pa; allowed: > 0"),
        ({"plate_mass_kg": -1e-3}, r"body\.plate_mass_kg = -0\.001 kg; allowed: >= 0"),
        ({"density_kg_m3": math.nan}, r"body\.density_kg_m3 = nan kg/m\^3; allowed: finite"),
        ({"n_segments": 1}, r"body\.n_segments = 1; allowed: >= 2 and <= 200"),
        ({"n_segments": 2.5}, r"body\.n_segments = 2\.5; allowed: an integer"),
        ({"chamber_radius_m": 0.016}, r"chamber_radius_m = 0\.016 m leaves no outer wall"),
        ({"chamber_radius_m": 0.007}, r"leaves no wall between adjacent chambers"),
        ({"poisson_ratio": 0.5}, r"body\.poisson_ratio = 0\.5; allowed: >= 0 and < 0\.5"),
    ],
)
def test_bad_body_values_name_parameter_value_and_range(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        BodyConfig(**kwargs)


def test_control_period_not_a_multiple_of_the_physics_step_is_refused():
    with pytest.raises(
        ConfigError, match=r"not an integer multiple .* \(refused rather than rounded\)"
    ):
        TwinConfig(sim=SimConfig(physics_dt_s=0.0015, control_period_s=0.02))
    # an exact multiple is accepted
    assert TwinConfig(sim=SimConfig(physics_dt_s=0.0005)).steps_per_control == 40


def test_unknown_keys_are_refused():
    with pytest.raises(ConfigError, match=r"unknown config key 'lenght_m'"):
        preset("paper").with_overrides({"lenght_m": 0.1})
    with pytest.raises(
        ConfigError, match=r"unknown config key 'body\.lenght_m'; allowed in \[body\]"
    ):
        preset("paper").with_overrides({"body.lenght_m": 0.1})
    with pytest.raises(ConfigError, match=r"preset = 'nope'; allowed: paper"):
        preset("nope")


def test_toml_round_trip(tmp_path):
    cfg = preset("paper").with_overrides(
        {"length_m": 0.12, "shear": True, "supply_pressure_pa": 7e4}
    )
    path = tmp_path / "robot.toml"
    path.write_text(cfg.to_toml())
    assert load_config(path) == cfg


def test_toml_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[body]\nlength_m = -1\n")
    with pytest.raises(ConfigError, match=r"body\.length_m = -1 m"):
        load_config(bad)
    bad.write_text("[bodyy]\nlength_m = 1\n")
    with pytest.raises(ConfigError, match=r"unknown config section 'bodyy'"):
        load_config(bad)
    with pytest.raises(ConfigError, match=r"does not exist"):
        load_config(tmp_path / "missing.toml")


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["model", "--length-m", "-0.1"], "body.length_m = -0.1 m; allowed: > 0 and <= 1 m"),
        (["model", "--n-segments", "1"], "body.n_segments = 1; allowed: >= 2"),
        (["model", "--set", "body.colour=red"], "unknown config key 'body.colour'"),
        (["simulate", "--physics-dt-s", "0.0015"], "not an integer multiple"),
        (["simulate", "--controller", "smc", "--model", "/nonexistent/arx.json"], "does not exist"),
        (["model", "--youngs-modulus-pa", "nan"], "allowed: finite"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(argv, fragment, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "twin.cli", *argv],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert fragment in lines[0]
    assert "Traceback" not in proc.stderr


def test_kpa_flags_reach_the_si_field():
    from twin.cli.config import config_from_args
    from twin.cli.main import build_parser

    args = build_parser().parse_args(
        ["simulate", "--actuation-pressure-kpa", "20", "--length-m", "0.12"]
    )
    cfg = config_from_args(args)
    assert cfg.experiment.actuation_pressure_pa == pytest.approx(20e3, rel=1e-12)
    assert cfg.body.length_m == 0.12
    assert replace(cfg, name="x").body == cfg.body
