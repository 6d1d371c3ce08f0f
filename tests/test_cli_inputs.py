"""Every input's fate is decided in one place (``twin.cli.config.config_inputs``).

Checked: a key set twice on the command line is an error naming both; every config field's
out-of-range value, typed as a flag, a ``--set`` or a TOML line, is refused in one line that
quotes what was typed; a property-based test over the config (any value either lands unchanged
in the config or is refused naming the input); commands refuse options they would ignore.
Nothing here writes outside its tmp folder.
"""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twin.cli.config import config_from_args, edge_unit
from twin.cli.main import build_parser, main
from twin.physics.config import SECTIONS, ConfigError, preset


def _cfg(*argv: str):
    return config_from_args(build_parser().parse_args(["simulate", *argv]))


def _err(*argv: str) -> str:
    """The one-line refusal of ``argv``: the config's ConfigError or argparse's own error."""
    import contextlib
    import io

    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            _cfg(*argv)
    except ConfigError as exc:
        return str(exc)
    except SystemExit:
        return err.getvalue().strip()
    raise AssertionError(f"{argv} accepted")


def test_flag_and_set_on_one_key_is_an_error_naming_both_in_either_order() -> None:
    for argv in (
        ("--youngs-modulus-pa", "69000", "--set", "body.youngs_modulus_pa=80000"),
        ("--set", "body.youngs_modulus_pa=80000", "--youngs-modulus-pa", "69000"),
    ):
        msg = _err(*argv)
        assert "--youngs-modulus-pa 69000" in msg and "--set body.youngs_modulus_pa=80000" in msg


def test_two_sets_of_one_key_and_the_two_unit_flags_are_errors() -> None:
    msg = _err("--set", "youngs_modulus_pa=1e5", "--set", "body.youngs_modulus_pa=2e5")
    assert "youngs_modulus_pa=1e5" in msg and "body.youngs_modulus_pa=2e5" in msg
    msg = _err("--supply-pressure-pa", "30000", "--supply-pressure-kpa", "30")
    assert "--supply-pressure-pa 30000" in msg and "--supply-pressure-kpa 30" in msg


def test_command_line_over_toml_over_preset(tmp_path) -> None:
    toml = tmp_path / "robot.toml"
    toml.write_text("[body]\nyoungs_modulus_pa = 80000\nplate_mass_kg = 0.012\n")
    cfg = _cfg("--config", str(toml), "--youngs-modulus-kpa", "75")
    assert cfg.body.youngs_modulus_pa == pytest.approx(75e3, rel=0, abs=1e-9)
    assert cfg.body.plate_mass_kg == 0.012  # from the file
    assert cfg.body.length_m == preset("paper").body.length_m  # from the preset


def test_perturbing_one_key_twice_is_an_error_not_compounded() -> None:
    from twin.experiments.perturb import parse_all

    with pytest.raises(ConfigError) as info:
        parse_all(["youngs_modulus=-20%", "body.youngs_modulus_pa=+20%"])
    assert "youngs_modulus=-20%" in str(info.value) and "+20%" in str(info.value)
    with pytest.raises(ConfigError):
        parse_all(["conductances=+10%", "pneumatics.exhaust_conductance_m3_s_pa=2e-9"])
    assert len(parse_all(["youngs_modulus=-20%", "damping=+30%"])) == 2


def _outside(f: dataclasses.Field) -> str:
    """A text value outside the field's allowed set."""
    md = f.metadata
    if md.get("choices"):
        return "no-such-choice"
    if isinstance(f.default, bool):
        return "maybe"
    if isinstance(f.default, tuple):
        return "1,2"  # wrong length
    if md.get("le") is not None or md.get("lt") is not None:
        bound = md["le"] if md.get("le") is not None else md["lt"]
        v = bound * 10 + 1
    elif md.get("ge") is not None:
        v = md["ge"] - 1
    elif md.get("gt") is not None:
        v = md["gt"]
    else:
        return "nan"
    return repr(int(v)) if isinstance(f.default, int) else repr(float(v))


FIELDS = [(section, f) for section, cls in SECTIONS.items() for f in dataclasses.fields(cls)]


@pytest.mark.parametrize(("section", "f"), FIELDS, ids=[f"{s}.{f.name}" for s, f in FIELDS])
def test_every_refused_value_names_what_the_user_typed(section, f, tmp_path) -> None:
    text = _outside(f)
    flag = "--" + f.name.replace("_", "-")
    msg = _err(flag, text)  # "--flag TEXT: ..." or argparse's "argument --flag: 'TEXT' ..."
    assert flag in msg and text in msg and "\n" not in msg, msg
    msg = _err("--set", f"{section}.{f.name}={text}")
    assert f"--set {section}.{f.name}={text}" in msg, msg
    edge = edge_unit(f.name, f.metadata.get("unit", ""))
    if edge and text != "nan":
        edge_flag = "--" + edge[0].replace("_", "-")
        value = repr(float(text) / edge[2])
        msg = _err(edge_flag, value)
        assert f"{edge_flag} {value}" in msg, msg
    toml = tmp_path / "c.toml"
    value = text if text not in ("maybe", "no-such-choice", "1,2") else f'"{text}"'
    toml.write_text(f"[{section}]\n{f.name} = {value}\n")
    msg = _err("--config", str(toml))
    assert str(toml) in msg and f.name in msg, msg


def test_derived_limits_name_the_input_not_the_derived_quantity() -> None:
    msg = _err("--youngs-modulus-kpa", "69000")  # too stiff for the 1 ms step
    assert msg.startswith("--youngs-modulus-kpa 69000:") and "youngs_modulus_pa <=" in msg
    msg = _err("--youngs-modulus-kpa", "1")  # cannot stand under its own weight
    assert msg.startswith("--youngs-modulus-kpa 1:") and "buckles" in msg
    msg = _err("--length-m", "1e308")
    assert msg.startswith("--length-m 1e308:")
    msg = _err("--set", "body.length_m=0.9")
    assert msg.startswith("--set body.length_m=0.9:") and "buckl" in msg
    msg = _err("--supply-pressure-kpa", "1e9")
    assert msg.startswith("--supply-pressure-kpa 1e9:") and "300000" in msg


_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from(["true", "false", "", "abc", "1,2,3,4,5,6", "0,0,0,0,0,0", "1e308"]),
)


@pytest.mark.slow  # 300 configs built and checked (63 s beside load 13)
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(FIELDS), _values)
def test_property_any_value_lands_unchanged_or_is_refused_naming_it(field, value) -> None:
    section, f = field
    text = value if isinstance(value, str) else repr(value)
    item = f"{section}.{f.name}={text}"
    try:
        cfg = _cfg("--set", item)
    except ConfigError as exc:
        assert str(exc).startswith(f"--set {item}"), str(exc)
        assert "\n" not in str(exc)
        return
    got = getattr(getattr(cfg, section), f.name)
    if isinstance(got, tuple):
        assert got == tuple(float(x) for x in text.split(","))
    elif isinstance(got, bool):
        assert got == (text == "true")
    elif isinstance(got, str):
        assert got == text
    else:
        assert math.isfinite(got) and got == pytest.approx(float(text), rel=1e-12, abs=0)


_hostile = st.sampled_from(
    [
        ("--rig", ""),
        ("--out", ""),
        ("--out", "   "),
        ("--length-m", "-1"),
        ("--length-m", "inf"),
        ("--n-segments", "2.5"),
        ("--physics-dt-s", "0"),
        ("--control-period-s", "0.0215"),
        ("--latency-s", "0.0005"),
        ("--supply-pressure-kpa", "1e6"),
        ("--actuation-pressure-kpa", "45"),
        ("--seed", "99999999999"),
        ("--perturb", "youngs_modulus=69"),
        ("--perturb", "nosuchkey=1"),
        ("--integrator", "rk5"),
        ("--set", "body=1"),
        ("--shear", "perhaps"),
    ]
)


@settings(max_examples=25, deadline=None)
@given(_hostile)
def test_property_hostile_cli_inputs_one_line_exit_2_no_folder(tmp_path_factory, pair) -> None:
    import contextlib
    import io
    import os

    where = tmp_path_factory.mktemp("cli")
    err = io.StringIO()
    old = os.getcwd()
    os.chdir(where)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(["simulate", *pair, "--no-rrd", "--duration-s", "0.04"])
    finally:
        os.chdir(old)
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    assert rc == 2, (pair, err.getvalue())
    assert len(lines) == 1 and "Traceback" not in err.getvalue(), err.getvalue()
    assert not any(where.iterdir()), "a refused run left something behind"


@pytest.mark.slow
@settings(max_examples=15, deadline=None)
@given(st.sampled_from(FIELDS), _values, st.booleans())
def test_property_any_flag_value_runs_or_is_one_line(tmp_path_factory, field, value, as_set):
    """End to end: ``twin simulate`` with one config input typed as a flag or a ``--set``: either
    the run completes with that value in its config.toml, or one line, exit 2, no folder."""
    import contextlib
    import io
    import os
    import tomllib

    section, f = field
    text = value if isinstance(value, str) else repr(value)
    typed = (
        ["--set", f"{section}.{f.name}={text}"]
        if as_set
        else ["--" + f.name.replace("_", "-"), text]
    )
    where = tmp_path_factory.mktemp("cli")
    err = io.StringIO()
    old = os.getcwd()
    os.chdir(where)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(["simulate", *typed, "--no-rrd", "--duration-s", "0.6", "--out", "run"])
    finally:
        os.chdir(old)
    if rc == 0:
        cfg = tomllib.loads((where / "run" / "config.toml").read_text())
        got = cfg[section][f.name]
        # the oracle parses what the run was given (a typed --duration-s is then overridden)
        want = _cfg(*typed, "--duration-s", "0.6").to_dict()[section][f.name]
        assert got == want or isinstance(got, list), got
        return
    msg = err.getvalue().strip()
    assert rc == 2 and len(msg.splitlines()) == 1 and "Traceback" not in msg, (typed, msg)
    assert typed[0] in msg, (typed, msg)
    assert not (where / "run").exists()


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["identify", "--data", "x.csv", "--rig", "/dev/null"], ("--data", "--rig")),
        (["identify", "--data", "x.csv", "--excitation", "prbs"], ("--data", "--excitation")),
        (["identify", "--data", "x.csv", "--cycles", "3"], ("--data", "--cycles")),
        (["identify", "--data", "x.csv", "--duration", "3"], ("--data", "--duration")),
        (["identify", "--p-max-kpa", "30"], ("--p-max-kpa", "cycle")),
        (["identify", "--excitation", "prbs", "--p-max-kpa", "1000"], ("--p-max-kpa", "40")),
        (["calibrate", "--data", "x.csv", "--cycles", "4"], ("--data", "--cycles")),
        (["simulate", "--rig", ""], ("--rig",)),
        (["identify", "--out", ""], ("--out",)),
        (["robustness", "--draws", "1000000000"], ("--draws", "100000")),
        (["robustness", "--workers", "1000"], ("--workers",)),
        (["calibrate", "--data", "x.csv", "--workers", "1000"], ("--workers",)),
        (["emulate", "--watchdog-ms", "-1"], ("--watchdog-ms", "65535")),
        (["emulate", "--watchdog-ms", "70000"], ("--watchdog-ms", "65535")),
        (["emulate", "--link-timeout-ms", "0"], ("--link-timeout-ms",)),
    ],
)
def test_commands_refuse_inputs_they_would_ignore(argv, named, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for word in named:
        assert word in err, err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("command", ["identify", "calibrate"])
def test_a_header_only_log_is_one_line(command, tmp_path, monkeypatch, capsys) -> None:
    log = tmp_path / "log.csv"
    log.write_text(
        "# softtwin run; control period 0.02 s; chamber 0; release sample 0\n"
        "time_s,angle_deg,direction_deg,signed_angle_deg,reference_deg,command_kpa,fresh,"
        "sample_age_s,p0_kpa,p1_kpa,p2_kpa,p3_kpa,p4_kpa,p5_kpa,valve0,valve1,valve2,valve3,"
        "valve4,valve5\n"
    )
    monkeypatch.chdir(tmp_path)
    assert main([command, "--data", str(log)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "0 samples" in err, err


def test_a_log_longer_than_any_run_is_refused_naming_the_limit(tmp_path, monkeypatch) -> None:
    import twin.ident.logs as logs
    from twin.ident.data import IdentificationError
    from twin.ident.logs import read_csv_columns

    log = tmp_path / "log.csv"
    log.write_text("time_s,x\n" + "".join(f"{0.02 * i},{i}\n" for i in range(30)))
    monkeypatch.setattr(logs, "MAX_LOG_SAMPLES", 29)
    with pytest.raises(IdentificationError, match="30 samples; allowed: at most 29"):
        read_csv_columns(log)
    monkeypatch.setattr(logs, "MAX_LOG_SAMPLES", 30)
    cols, _ = read_csv_columns(log)
    assert cols["x"].tolist() == [float(i) for i in range(30)]


def test_a_model_the_smc_refuses_is_refused_before_the_rig_moves() -> None:
    import numpy as np

    from controllers.arx_model import ArxModel
    from controllers.base import ControllerError
    from twin.experiments.jobs import RunJob, run_all

    # B zeros: 1 z + 2.5 -> z = -2.5, outside the unit circle (what `identify --rig` selected)
    nmp = ArxModel(A=np.array([1.6, -0.7]), B=np.array([1e-6, 2.5e-6]), dt=0.02,
                   y_unit="rad", u_unit="Pa", noise_std=1e-4, residual_bound=3e-4)  # fmt: skip
    cfg = preset("paper")
    jobs = [
        RunJob("open", "open", {}, cfg),
        RunJob(
            "smc_b20", "smc", {"m": 1.0, "b": 20.0, "k_bar": 500.0, "variant": "robust"}, cfg, nmp
        ),
    ]  # fmt: skip  (--smc robust: u_eq inverts B(z))
    opened: list[object] = []

    def opener(request):  # the rig: must not be opened at all
        opened.append(request)
        raise AssertionError("the rig was opened")

    with pytest.raises((ControllerError, ValueError), match="zeros"):
        run_all(jobs, opener=opener)
    assert opened == []
