"""``--perturb`` for any config key: parsing, applying (relative, absolute, combined), errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

from twin.experiments.perturb import parse_all, parse_perturbation, perturbed
from twin.physics.config import ConfigError, TwinConfig

NOM = TwinConfig()


def test_relative_change_of_any_key() -> None:
    cfg = perturbed(NOM, parse_all(["pneumatics.valve_delay_s=+100%", "body.length_m=-10%"]))
    assert cfg.pneumatics.valve_delay_s == pytest.approx(2.0 * NOM.pneumatics.valve_delay_s)
    assert cfg.body.length_m == pytest.approx(0.9 * NOM.body.length_m, rel=1e-12)
    assert cfg.body.plate_mass_kg == NOM.body.plate_mass_kg  # untouched


def test_absolute_value_in_si_and_unique_field_name() -> None:
    cfg = perturbed(NOM, parse_all(["supply_pressure_pa=36000"]))
    assert cfg.pneumatics.supply_pressure_pa == 36000.0


def test_one_key_twice_is_refused_not_compounded() -> None:
    with pytest.raises(ConfigError, match=r"damping=\+10%.*body.damping_beta_s=\+10%"):
        parse_all(["damping=+10%", "body.damping_beta_s=+10%"])


def test_alias_for_both_conductances() -> None:
    ps = parse_perturbation("conductances=-30%")
    cfg = perturbed(NOM, ps)
    p0 = NOM.pneumatics
    assert cfg.pneumatics.inflate_conductance_m3_s_pa == pytest.approx(
        0.7 * p0.inflate_conductance_m3_s_pa
    )
    assert cfg.pneumatics.exhaust_conductance_m3_s_pa == pytest.approx(
        0.7 * p0.exhaust_conductance_m3_s_pa
    )


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("body.stiffness=-20%", "unknown config key"),
        ("nosuch.key=1", "unknown config section"),
        ("body.length_m=abc%", "not a number"),
        ("body.length_m", "allowed"),
        ("body.length_m=-100%", "> -100%"),
    ],
)
def test_parse_errors_name_the_problem(text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_perturbation(text)


def test_out_of_the_config_range_after_applying() -> None:
    with pytest.raises(ConfigError, match="youngs_modulus_pa"):
        perturbed(NOM, parse_all(["body.youngs_modulus_pa=-5"]))


def test_cli_bad_perturbation_is_one_line_and_exit_2(tmp_path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "twin.cli", "simulate", "--perturb", "body.stiffness=-20%",
         "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "body.stiffness" in lines[0] and "Traceback" not in proc.stderr


@pytest.mark.parametrize("command", ["simulate", "compare", "sweep", "robustness"])
def test_smc_flag_selects_the_paper_law(command: str) -> None:
    from twin.cli.control_args import smc_variant
    from twin.cli.main import build_parser

    extra = ["--param", "b", "--values", "20"] if command == "sweep" else []
    args = build_parser().parse_args(
        [command, *extra, "--smc", "paper", "--perturb", "damping=-30%"]
    )
    assert smc_variant(args) == {"variant": "paper"}
    assert args.perturb == ["damping=-30%"]
    default = build_parser().parse_args([command, *extra])
    assert smc_variant(default) == {"variant": "tracking"} and default.perturb == []


def test_simulate_smc_paper_builds_the_paper_controller() -> None:
    from twin.cli.commands import controller_params
    from twin.cli.main import build_parser

    args = build_parser().parse_args(["simulate", "--controller", "smc", "--smc", "paper"])
    assert controller_params(args)["variant"] == "paper"
