"""The identify CLI building blocks: options, collect contract, files written, exit codes."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter

from controllers.arx_model import ArxModel
from twin.cli.identify import add_identify_arguments, run_identify
from twin.experiments.runlog import RunRecord
from twin.ident.excitation import Schedule

ROOT = Path(__file__).resolve().parents[1]
A_TRUE = -np.real(np.poly([0.93 * np.exp(0.35j), 0.93 * np.exp(-0.35j), 0.5]))[1:]
B_TRUE = np.array([4e-6, 2e-6])


def parse(*argv: str) -> argparse.Namespace:
    return add_identify_arguments(argparse.ArgumentParser()).parse_args(list(argv))


def fake_plant(schedule: Schedule, noise: float = 0.0, seed: int = 0):
    """Chamber pressure from valve states (first-order fill/vent) or setpoints, angle from a
    known 3rd-order ARX in pressure; returns t [s], u [Pa], y [rad]."""
    N = len(schedule)
    p = np.zeros(N)
    for k in range(1, N):
        if schedule.kind == "cycle":
            s = schedule.values[k - 1]
            target = 30e3 if s == 1 else (p[k - 1] if s == 2 else 0.0)
            p[k] = p[k - 1] + 0.3 * (target - p[k - 1])
        else:
            p[k] = p[k - 1] + 0.5 * (schedule.values[k - 1] - p[k - 1])
    y = lfilter(np.concatenate(([0.0], B_TRUE)), np.concatenate(([1.0], -A_TRUE)), p)
    y = y + noise * np.random.default_rng(seed).standard_normal(N)
    return np.arange(N) * schedule.dt, p, y


def as_record(schedule: Schedule) -> RunRecord:
    t, p, y = fake_plant(schedule)
    N = t.size
    pressure = np.zeros((N, 6))
    pressure[:, schedule.chamber] = p
    valves = np.full((N, 6), 3)
    if schedule.kind == "cycle":
        valves[:, schedule.chamber] = schedule.values
    return RunRecord(
        dt=schedule.dt,
        chamber=schedule.chamber,
        t_s=t,
        angle_rad=np.abs(y),
        direction_rad=np.zeros(N),
        signed_angle_rad=y,
        reference_rad=np.zeros(N),
        command_pa=np.zeros(N),
        pressure_pa=pressure,
        valve_state=valves,
        fresh=np.ones(N, dtype=bool),
        sample_age_s=np.zeros(N),
    )


def test_cycle_run_writes_model_and_report(tmp_path, capsys):
    seen = {}

    def collect(schedule):
        seen["schedule"] = schedule
        return fake_plant(schedule, noise=1e-5)

    args = parse("--orders", "1-4", "--cycles", "10", "--out", str(tmp_path))
    assert run_identify(args, collect) == 0
    sched = seen["schedule"]
    assert sched.kind == "cycle" and len(sched) == 1000 and sched.chamber == 0
    out = capsys.readouterr().out
    assert "selected: n=3 m=2" in out and "free val" in out
    model = ArxModel.load(tmp_path / "arx_model.json")
    assert (model.n, model.m) == (3, 2)
    assert model.is_stable()
    np.testing.assert_allclose(model.A, A_TRUE, rtol=0.02)
    rep = model.meta["identification"]["report"]
    assert rep["fit_free_run_val_pct"] >= 90.0
    assert model.meta["identification"]["validation"]["cycles"] == 3  # last 30 % of 10 cycles
    ident = json.loads((tmp_path / "identification.json").read_text())
    assert len(ident["candidates"]) == 16
    assert ident["model"]["A"] == model.A.tolist()


def test_prbs_run_with_record_and_json(tmp_path, capsys):
    args = parse(
        "--excitation", "prbs", "--order", "3", "--nb", "2", "--method", "iv", "--json",
        "--cycles", "10", "--out", str(tmp_path), "--chamber", "3",
    )  # fmt: skip
    assert run_identify(args, as_record) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["selected"]["method"] == "iv" and d["selected"]["n"] == 3
    assert d["provenance"]["schedule"]["kind"] == "prbs"
    assert d["provenance"]["schedule"]["chamber"] == 3
    np.testing.assert_allclose(d["model"]["A"], A_TRUE, rtol=1e-6)


def test_data_file_run(tmp_path, capsys):
    sched = __import__("twin.ident.excitation", fromlist=["x"]).cycle_schedule(cycles=6, chamber=2)
    csv_path = as_record(sched).write_csv(tmp_path / "run.csv")
    args = parse("--data", str(csv_path), "--orders", "2-3", "--out", str(tmp_path / "o"))
    assert run_identify(args) == 0
    model = ArxModel.load(tmp_path / "o" / "arx_model.json")
    assert model.meta["identification"]["source"]["input_column"] == "p2_kpa"
    assert (model.n, model.m) == (3, 2)
    capsys.readouterr()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--data", "missing.csv"], "twin identify: error: log file 'missing.csv' does not exist"),
        (["--orders", "6-1"], "twin identify: error: order range '6-1'"),
        (["--validation-fraction", "0"], "twin identify: error: validation fraction = 0.0"),
        (["--cycles", "0"], "twin identify: error: cycles = 0"),
    ],
)
def test_bad_input_exit_2_one_line(tmp_path, capsys, argv, message):
    args = parse(*argv, "--out", str(tmp_path))
    assert run_identify(args, fake_plant) == 2
    err = capsys.readouterr().err
    assert err.startswith(message)
    assert err.count("\n") == 1


def test_package_imports_no_mujoco():
    code = (
        "import sys, twin.ident, twin.cli.identify, twin.ident.bench;"
        " print('mujoco' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
        env={"PYTHONPATH": str(ROOT)},
    )  # fmt: skip
    assert out.stdout.strip() == "False"


def test_benchmark_rows():
    from twin.ident.bench import run_benchmarks

    rows = run_benchmarks(samples=5000, repeats=3)
    assert [r["name"] for r in rows] == ["arx_fit_ls_3_3", "arx_fit_iv_3_3", "order_grid_36"]
    for r in rows:
        assert set(r) == {"name", "value", "unit", "note"}
        assert r["unit"] == "ms" and 0 < r["value"] < 60_000


def test_options_the_caller_already_has_are_kept(tmp_path, capsys):
    p = argparse.ArgumentParser()
    p.add_argument("--chamber", dest="cfg_chamber", type=int, default=5)
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", default=None)
    add_identify_arguments(p)  # must not raise on the duplicate option strings
    args = p.parse_args(["--orders", "3", "--nb", "2", "--out", str(tmp_path), "--cycles", "4"])
    assert args.cfg_chamber == 5 and not hasattr(args, "chamber")
    assert run_identify(args, fake_plant) == 0
    assert (tmp_path / "arx_model.json").is_file()
    capsys.readouterr()


def test_extra_final_sample_keeps_whole_cycle_split(tmp_path, capsys):
    def collect(schedule):
        t, u, y = fake_plant(schedule)
        return np.append(t, t[-1] + schedule.dt), np.append(u, u[-1]), np.append(y, y[-1])

    args = parse("--orders", "3", "--nb", "2", "--cycles", "5", "--json", "--out", str(tmp_path))
    assert run_identify(args, collect) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["data"]["validation"]["segment"] == [300, 501]  # last 2 of 5 cycles (+1 sample)
    assert d["data"]["estimation"]["cycles"] == 3
