"""Bad input to any command: one line naming the input and what is allowed, exit 2, no traceback,
no run folder left behind; good runs mark their folder completed. Also examples/robot.toml."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from twin.cli.main import main

ROOT = Path(__file__).resolve().parents[1]


def _files(tmp: Path) -> dict[str, Path]:
    binary = tmp / "binary.csv"
    binary.write_bytes(bytes(range(256)) * 8)
    full = tmp / "full"
    full.mkdir()
    (full / "old.txt").write_text("earlier results")
    afile = tmp / "afile"
    afile.write_text("x")
    return {"dir": tmp, "binary": binary, "full": full, "file": afile}


# (argv with {placeholders}, text the one line must contain)
CASES = [
    (["simulate", "--controller", "nosuch"], "invalid choice: 'nosuch'"),
    (["simulate", "--youngs-modulus-pa", "1e6", "--youngs-modulus-kpa", "1000"], "both given"),
    (["simulate", "--actuation-pressure-kpa", "100"], "supply_pressure_pa"),
    (["simulate", "--duration-s", "1e12"], "samples"),
    (["simulate", "--duration-s", "nan"], "duration_s"),
    (["simulate", "--physics-dt-s", "0"], "physics_dt_s"),
    # the board's 0.5 ms regulator tick on a 0.2 ms physics step: refused, not rounded
    (
        ["simulate", "--set", "pneumatics.actuation=board", "--physics-dt-s", "0.0002"],
        "whole multiple of sim.physics_dt_s",
    ),
    (["simulate", "--config", "{dir}"], "{dir}"),
    (["simulate", "--config", "{binary}"], "binary.csv"),
    (["simulate", "--model", "{dir}"], "{dir}"),
    (["simulate", "--set", "nosuch.key=1"], "nosuch"),
    (["simulate", "--set", "novalue"], "KEY=VALUE"),
    (["simulate", "--out", "{full}"], "--overwrite"),
    (["simulate", "--out", "{file}"], "is a file"),
    (["simulate", "--out", "/proc/twin-cannot-write-here"], "cannot be written"),
    (["simulate", "--chamber", "9"], "chamber"),
    (["simulate", "--controller", "smc", "--b", "-5"], "--b -5: impedance b = -5"),
    (
        ["simulate", "--controller", "smc", "--m", "0"],
        "--m 0: impedance m = 0; allowed: finite, > 0",
    ),
    (["sweep", "--param", "b", "--values", "10", "20", "--k", "nan"], "--k nan"),
    (["trajectory", "--b", "inf"], "--b inf"),
    (["identify", "--data", "{dir}"], "is a directory"),
    (["identify", "--data", "{binary}"], "binary.csv"),
    (["identify", "--data", "{dir}/none.csv"], "does not exist"),
    (["identify", "--order", "0"], "--order"),
    (["identify", "--orders", "3-1"], "order range"),
    (["identify", "--nb", "x"], "order range"),
    (["identify", "--chamber", "6"], "chamber '6'"),
    (["identify", "--cycles", "100000000"], "samples"),
    (["identify", "--columns", "when=t"], "--columns"),
    (["identify", "--method", "magic"], "invalid choice"),
    (["trajectory", "--chambers", "0", "7"], "chamber '7'"),
    (["trajectory", "--chambers", "x"], "chamber 'x'"),
    (["sweep", "--param", "b", "--values", "abc"], "invalid"),
    (["sweep", "--param", "initial", "--values", "100"], "supply"),
    (["compare", "--perturb", "nosuch=5%"], "--perturb"),
    (["emulate", "--max-pressure-kpa", "1e9"], "--max-pressure-kpa"),
    (["emulate", "--sensor-drop", "2"], "probability"),
    (["view", "{dir}/none.rrd"], "none.rrd"),
    (["model", "--n-segments", "-3"], "n_segments"),
]


@pytest.mark.parametrize(("argv", "needle"), CASES, ids=[" ".join(c[0]) for c in CASES])
def test_bad_input_is_one_line_exit_2(argv, needle, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a default run folder would land here: there must be none
    f = _files(tmp_path)
    argv = [a.format(**f) for a in argv]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert needle.format(**f) in err, err
    assert not (tmp_path / "runs").exists()
    assert [p.name for p in f["full"].iterdir()] == ["old.txt"]


def test_overwrite_and_completed_status(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("x")
    argv = ["simulate", "--duration-s", "0.2", "--no-rrd", "--out", str(out)]
    assert main(argv) == 2
    assert main([*argv, "--overwrite"]) == 0
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "completed" and status["command"] == "simulate"
    assert (out / "timeseries.csv").is_file()


def test_simulate_folder_repeats_the_controller(tmp_path, capsys):
    out = tmp_path / "pid"
    rc = main(["simulate", "--controller", "pid", "--k1", "1", "--k2", "1.5", "--duration-s",
               "0.3", "--no-rrd", "--json", "--out", str(out)])  # fmt: skip
    assert rc == 0
    info = json.loads((out / "metrics.json").read_text())["controller_design"]
    assert info["kind"] == "pid"
    assert (info["params"]["k1"], info["params"]["k2"]) == (1.0, 1.5)


def test_example_robot_toml_runs(tmp_path, capsys):
    example = ROOT / "examples" / "robot.toml"
    out = tmp_path / "ex"
    rc = main(["simulate", "--config", str(example), "--duration-s", "0.3", "--no-rrd",
               "--json", "--out", str(out)])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    used = tomllib.loads((out / "config.toml").read_text())
    given = tomllib.loads(example.read_text())
    assert used["body"]["length_m"] == given["body"]["length_m"]
    assert (
        used["experiment"]["actuation_pressure_pa"] == given["experiment"]["actuation_pressure_pa"]
    )
    assert used["experiment"]["duration_s"] == 0.3  # the flag over the file
    metrics = json.loads(capsys.readouterr().out)["metrics"]
    assert metrics["settled"] is (metrics["settling_time_s"] is not None)
