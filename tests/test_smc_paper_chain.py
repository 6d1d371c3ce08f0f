"""The paper's chain on the twin: ``twin identify --excitation cycle`` (the inflate-hold-deflate
cycles, ARX order grid) fits a model of the measured pressure; the robust SMC (the law that
takes such a model; the tracking default needs one from the signed command) designed on it
beats open loop on the nominal and the bluetooth twin (with the margins of
``twin.experiments.metrics.beats_open_loop``, on the TRUE plate angle) and comes to rest
(last second within 0.5 deg)."""

from __future__ import annotations

import pytest

from controllers.arx_model import ArxModel
from twin.cli.main import main
from twin.experiments.design import ControllerDesign
from twin.experiments.robustness import (
    SCENARIOS,
    beats,
    scenario_config,
    true_angle_run,
    true_metrics,
)
from twin.physics.config import TwinConfig

pytestmark = pytest.mark.slow
NOMINAL = TwinConfig()


@pytest.fixture(scope="module")
def cycle_model(tmp_path_factory) -> ArxModel:
    out = tmp_path_factory.mktemp("identify")
    rc = main(["identify", "--excitation", "cycle", "--no-rrd", "--out", str(out), "--overwrite"])
    assert rc == 0
    return ArxModel.load(out / "arx_model.json")


def _run(cfg, kind, params, model):
    ctrl = ControllerDesign(NOMINAL, model=model).controller(kind, params)
    return true_metrics(*true_angle_run(cfg, ctrl))


@pytest.mark.parametrize("scenario", ["nominal", "bluetooth"])
def test_smc_on_the_cycle_model_beats_open_loop(cycle_model, scenario):
    assert cycle_model.meta.get("command_to_input_delay") == 1  # the input timing identified
    cfg = scenario_config(NOMINAL, SCENARIOS[scenario])
    open_row = _run(cfg, "open", {}, cycle_model)
    for b in (20.0, 25.0):
        p = {"m": 1.0, "b": b, "k_bar": 500.0, "variant": "robust"}
        row = _run(cfg, "smc", p, cycle_model)
        assert all(beats(row, open_row).values()), (b, row, open_row)
        assert row["last_s_max_abs_deg"] <= 0.5
        assert row["switches_per_s_last_s"] <= 5.0
