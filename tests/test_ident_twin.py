"""Identification on the twin, as a user runs it: the paper's inflate-hold-deflate experiment."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from controllers.arx_model import ArxModel
from twin.ident import load_log


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    out = tmp_path_factory.mktemp("identify")
    proc = subprocess.run(
        [sys.executable, "-m", "twin.cli", "identify", "--json", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    return out, json.loads(proc.stdout)


def test_selected_model_is_stable_and_fits_held_out_cycles(identified):
    out, report = identified
    sel = report["selected"]
    assert sel["stable"] is True
    assert sel["fit_free_run_val_pct"] >= 90.0
    assert sel["B0_significant"] is True
    model = ArxModel.load(out / "arx_model.json")
    assert model.is_stable() and model.dt == pytest.approx(0.02, rel=1e-12)
    assert (model.y_unit, model.u_unit) == ("rad", "Pa")
    assert model.matlab_orders == (sel["n"], sel["m"], 1)
    # its input is the measured chamber pressure: the SMC must know a command lands a period later
    assert model.meta["command_to_input_delay"] == 1


def test_the_run_log_refits_to_the_same_model(identified):
    """The CSV the twin wrote is what a rig log looks like: fitting it gives the same model."""
    out, report = identified
    sel = report["selected"]
    data = load_log(out / "timeseries.csv")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "twin.cli",
            "identify",
            "--data",
            str(out / "timeseries.csv"),
            "--order",
            str(sel["n"]),
            "--nb",
            str(sel["m"]),
            "--json",
            "--out",
            str(out / "refit"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    refit = ArxModel.load(out / "refit" / "arx_model.json")
    original = ArxModel.load(out / "arx_model.json")
    refit_report = json.loads(proc.stdout)["selected"]
    # The log marks cycle starts where the APPLIED valve state changes (one valve delay after the
    # command), so the hold-out split can move by a sample; single ARX coefficients from
    # inflate-hold-deflate data are weakly determined (see the notes), the responses are not.
    assert refit_report["fit_free_run_val_pct"] == pytest.approx(
        sel["fit_free_run_val_pct"], abs=1.5
    )
    from twin.ident import fit_percent, simulate

    y_orig = simulate(original, data.u, data.y)
    y_refit = simulate(refit, data.u, data.y)
    assert fit_percent(y_orig, y_refit) > 97.0
    assert len(data) > 900
