"""``twin calibrate`` end to end on a log the twin wrote with known, non-default parameters,
sensor noise (0.2 deg) and latency (15 ms, the plant's own sample history).

The log is made by the command line itself (``twin identify --config TRUE.toml`` plays the
paper's cycles on the twin and writes ``timeseries.csv``); the model is then exact and the only
error is the noise, so each estimate must lie within 3 of its own stds of the truth, and each
std must be small enough to be useful (same tolerances as tests/test_calibration_fit.py). The
written ``config.toml`` is read back by other commands through ``--config`` alone.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_rig_support import Emulator

from twin.calibration import fit_percent, load_log
from twin.cli.main import main
from twin.physics.config import TwinConfig, load_config

TRUE = {
    "body.youngs_modulus_pa": 80e3,  # default 69e3
    "body.damping_beta_s": 0.018,  # default 0.022
    "sensor.latency_s": 0.015,  # default 0
}
TOL = {"body.youngs_modulus_pa": 0.01, "body.damping_beta_s": 0.02, "sensor.latency_s": 0.001}
CYCLES = 4  # 3 fit, 1 validates
KEYS = set(TRUE)


def _twin(argv: list[str], capsys) -> tuple[int, str, str]:
    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.fixture(scope="module")
def true_log(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("truth")
    cfg = TwinConfig().with_overrides(
        TRUE | {"sensor.noise_std_rad": math.radians(0.2), "sensor.seed": 3}
    )
    (d / "true.toml").write_text(cfg.to_toml())
    rc = main(["identify", "--config", str(d / "true.toml"), "--cycles", str(CYCLES),
               "--orders", "2", "--no-rrd", "--json", "--out", str(d / "rig")])  # fmt: skip
    assert rc == 0
    return d / "rig" / "timeseries.csv"


@pytest.fixture(scope="module")
def calibrated(true_log, tmp_path_factory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("cal") / "run"
    argv = ["calibrate", "--data", str(true_log), "--params", ",".join(TRUE), "--starts", "1",
            "--json", "--out", str(out)]  # fmt: skip
    proc = subprocess.run([sys.executable, "-m", "twin.cli", *argv], capture_output=True,
                          text=True, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # --json is quiet: no progress lines
    return json.loads(proc.stdout), out


def test_json_has_the_keys_and_recovers_the_truth(calibrated):
    js, out = calibrated
    assert {"parameters", "fit_free_run_val_pct", "fit_nominal_val_pct", "config"} <= set(js)
    assert set(js["parameters"]) == KEYS
    assert js["config"] == str(out / "config.toml")
    assert js["undetermined"] == [] and js["warnings"] == []
    for key, true in TRUE.items():
        p = js["parameters"][key]
        assert set(p) >= {"value", "std", "initial"} and p["determined"]
        section, name = key.split(".")
        assert p["initial"] == getattr(getattr(TwinConfig(), section), name) != true
        assert abs(p["value"] - true) < 3 * p["std"], (key, p, true)
        tol = TOL[key] if key == "sensor.latency_s" else TOL[key] * true
        assert 0 < p["std"] < tol, (key, p["std"], tol)
    assert js["fit_free_run_val_pct"] >= 90.0
    assert js["fit_free_run_val_pct"] > js["fit_nominal_val_pct"] + 10.0


def test_written_config_reproduces_the_log_through_the_cli(calibrated, true_log, capsys, tmp_path):
    js, out = calibrated
    cfg = load_config(out / "config.toml")
    assert cfg.sensor.latency_s == pytest.approx(0.015, abs=0.0005 + 1e-12)  # whole 1 ms steps
    for key in ("body.youngs_modulus_pa", "body.damping_beta_s"):
        section, name = key.split(".")
        assert getattr(getattr(cfg, section), name) == pytest.approx(js["parameters"][key]["value"])
    # twin simulate reads it back: the config it ran with is the calibrated one
    rc, _, err = _twin(["simulate", "--config", str(out / "config.toml"), "--json",
                              "--no-rrd", "--out", str(tmp_path / "sim")], capsys)  # fmt: skip
    assert rc == 0, err
    assert load_config(tmp_path / "sim" / "config.toml") == cfg
    # the paper's cycles on the twin made from config.toml alone match the log's held-out cycles
    rc, _, err = _twin(["identify", "--config", str(out / "config.toml"), "--cycles",
                        str(CYCLES), "--orders", "2", "--no-rrd", "--json",
                        "--out", str(tmp_path / "replay")], capsys)  # fmt: skip
    assert rc == 0, err
    log, again = load_log(true_log), load_log(tmp_path / "replay" / "timeseries.csv")
    split = log.split_index(0.7)
    assert split == 301  # 3 of 4 cycles of 100 periods fit; sample 0 is rest
    val = slice(split, None)
    assert fit_percent(log.angle_rad[val], again.angle_rad[val]) >= 90.0


def test_figure_and_recording(calibrated):
    from rerun.chunk import RrdReader

    from tests.test_viz import read, series

    js, out = calibrated
    png = out / "calibration.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    full = json.loads((out / "calibration.json").read_text())
    assert full["parameters"] == js["parameters"]
    ents = read(out / "calibration.rrd")
    assert {"/plots/deg/measured", "/plots/deg/calibrated_twin", "/plots/deg/nominal_twin"} <= set(
        ents
    )
    log = load_log(js["log"])
    t, v = series(ents["/plots/deg/measured"], "Scalars:scalars")
    np.testing.assert_allclose(t, log.t, atol=1e-9)
    np.testing.assert_allclose([x[0] for x in v], np.degrees(log.angle_rad), rtol=1e-9, atol=1e-9)
    _, cal = series(ents["/plots/deg/calibrated_twin"], "Scalars:scalars")
    val = slice(301, None)
    got = fit_percent(log.angle_rad[val], np.radians([x[0] for x in cal])[val])
    assert got == pytest.approx(js["fit_free_run_val_pct"], abs=1e-6)
    assert len(RrdReader(out / "calibration.rrd").blueprints()) == 1


def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


def _column_dropped(lines: list[str], names: set[str]) -> list[str]:
    cols = lines[1].split(",")
    keep = [i for i, c in enumerate(cols) if c not in names]
    return [lines[0]] + [",".join(ln.split(",")[i] for i in keep) for ln in lines[1:]]


def _bad_logs(lines: list[str]) -> dict[str, tuple[list[str], str]]:
    cols = lines[1].split(",")
    cell = lines[9].split(",")
    cell[cols.index("p0_kpa")] = "abc"
    valves_p = {f"valve{i}" for i in range(6)} | {f"p{i}_kpa" for i in range(6)}
    return {
        "missing": (_column_dropped(lines, {"signed_angle_deg", "angle_deg"}),
                    "column signed_angle_deg missing"),
        "period": ([lines[0].replace("control period 0.02 s", "control period 0.01 s"),
                    *lines[1:]], "control period 0.01 s in the header"),
        "cell": ([*lines[:9], ",".join(cell), *lines[10:]], "line 10, column p0_kpa: 'abc'"),
        "short": (lines[:12], "10 samples; too short"),
        "inputs": (_column_dropped(lines, valves_p), "no inputs to replay"),
    }  # fmt: skip


def test_bad_logs_exit_2_with_one_line(true_log, tmp_path, capsys):
    for name, (lines, message) in _bad_logs(_lines(true_log)).items():
        path = tmp_path / f"{name}.csv"
        path.write_text("\n".join(lines) + "\n")
        out = tmp_path / f"out-{name}"
        rc, stdout, err = _twin(["calibrate", "--data", str(path), "--out", str(out)], capsys)
        assert rc == 2, (name, err)
        assert stdout == "" and len(err.strip().splitlines()) == 1, (name, err)
        assert err.startswith("twin calibrate: error: ") and message in err, (name, err)
        assert not out.exists()  # nothing written for a log that cannot be used
    for argv, message in (
        (["--params", "body.nope"], "parameter 'body.nope'"),
        (["--starts", "0"], "--starts = 0; allowed: 1..20"),
        (["--replay", "pressures", "--params", "pneumatics.valve_delay_s,youngs_modulus_pa",
          "--fit-fraction", "0.95"], "--fit-fraction = 0.95"),
    ):  # fmt: skip
        rc, _, err = _twin(["calibrate", "--data", str(true_log), *argv], capsys)
        assert rc == 2 and len(err.strip().splitlines()) == 1 and message in err, err


@pytest.fixture
def emulator():
    """``twin emulate`` in its own process with a generous watchdog (a loaded CI machine must
    not trip it: the watchdog has its own tests)."""
    with Emulator("--watchdog-ms", "3000", "--link-timeout-ms", "10000", plant=None) as emu:
        yield emu.path


@pytest.mark.slow
def test_calibrate_on_the_virtual_rig(emulator, tmp_path):
    """Records the paper's cycles on the virtual rig (the default twin behind a pty, a protocol
    v3 board), then calibrates from a start 15 % and 40 % off: E and the damping of the default
    twin come back within 3 of their stds. The board applies each command when it arrives,
    late within its period on a loaded host, and reports when (``valves_since_s``); the
    replay puts each switch there, so the host's lateness is not turned into damping. The valve
    delay (the emulator steps its physics on a 1 ms grid: a switch lands up to 1 ms off the
    board's stamp) and the sensor latency (the board's sample age, median) are fitted too."""
    argv = ["calibrate", "--rig", emulator, "--cycles", "3", "--params",
            "body.youngs_modulus_pa,body.damping_beta_s,pneumatics.valve_delay_s,sensor.latency_s",
            "--starts", "1", "--json",
            "--no-rrd", "--out", "cal", "--preset", "paper", "--youngs-modulus-pa", "58650",
            "--damping-beta-s", "0.0308"]  # fmt: skip
    proc = subprocess.run([sys.executable, "-m", "twin.cli", *argv], capture_output=True,
                          text=True, cwd=tmp_path, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    js = json.loads(proc.stdout)
    print(json.dumps(js["parameters"]), js["fit_free_run_val_pct"])  # shown with pytest -rP
    folder = tmp_path / "cal"
    assert json.loads((folder / "rig_status.json").read_text())["status"] == "completed"
    log = load_log(folder / "timeseries.csv")
    assert log.cycle_starts.size == 3 and log.valves is not None
    assert log.valves_since is not None and np.isfinite(log.valves_since).all()
    default = TwinConfig()
    for key, true in (("body.youngs_modulus_pa", default.body.youngs_modulus_pa),
                      ("body.damping_beta_s", default.body.damping_beta_s)):  # fmt: skip
        p = js["parameters"][key]
        assert p["initial"] != pytest.approx(true, rel=0.1)
        assert p["determined"] and abs(p["value"] - true) < 3 * p["std"], (key, p, true)
    assert js["fit_free_run_val_pct"] >= 95.0
    assert (folder / "config.toml").exists() and (folder / "calibration.png").exists()


@pytest.mark.slow
def test_calibrate_each_chamber_on_the_virtual_rig(emulator, tmp_path):
    """The six-chamber experiment through the command line, small: ``--rig PTY --chambers 0,3``
    records two paper cycles of chamber 0, then of chamber 3, on the virtual rig (the default,
    symmetric twin behind a pty) and calibrates on both logs with chamber 3's area deviation
    (relative to chamber 0, the reference) among the parameters. Each log holds its own
    chamber's cycles and only that chamber is driven; the per-chamber key is in the JSON with
    its determined flag and the undetermined list agrees with the flags."""
    area = "body.chamber_area_deviation[3]"
    argv = ["calibrate", "--rig", emulator, "--chambers", "0,3", "--cycles", "2",
            "--params", f"body.youngs_modulus_pa,body.damping_beta_s,{area}", "--starts", "1",
            "--json", "--no-rrd", "--out", "cal", "--preset", "paper"]  # fmt: skip
    proc = subprocess.run([sys.executable, "-m", "twin.cli", *argv], capture_output=True,
                          text=True, cwd=tmp_path, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    js = json.loads(proc.stdout)
    print(json.dumps(js["parameters"]), js["fit_free_run_val_pct"])  # shown with pytest -rP
    folder = tmp_path / "cal"
    for c in (0, 3):
        log = load_log(folder / f"timeseries_chamber{c}.csv")
        assert log.chamber == c and log.cycle_starts.size == 2, (c, log.cycle_starts)
        assert log.driven_chambers() == [c]
        assert log.valves_since is not None and np.isfinite(log.valves_since).all()
    assert sorted(Path(p).name for p in js["log"]) == [
        "timeseries_chamber0.csv", "timeseries_chamber3.csv"
    ]  # fmt: skip
    params = js["parameters"]
    assert set(params) == {"body.youngs_modulus_pa", "body.damping_beta_s", area}
    for key, p in params.items():
        assert isinstance(p["determined"], bool) and p["interval_95"] is not None, (key, p)
    assert js["undetermined"] == [k for k, p in params.items() if not p["determined"]]
    lo, hi = params[area]["interval_95"]
    assert lo <= 0.0 <= hi, params[area]  # the virtual rig's chambers are identical
    assert (folder / "calibration.png").exists() and (folder / "config.toml").exists()
