"""scripts/model_bank_bound.py: the oracle design carries the draw's own body (issue 20)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from twin.experiments import robustness as rb
from twin.experiments.identification import identify_command_model
from twin.physics.config import TwinConfig

pytestmark = pytest.mark.slow  # two identifications (20 s of twin each) and six runs

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("bank", ROOT / "scripts/model_bank_bound.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def nominal_and_model():
    nominal = TwinConfig()
    return nominal, identify_command_model(nominal)


def test_no_keys_the_oracle_is_the_nominal_design(nominal_and_model):
    """With no parameter in the bank the oracle's model is the nominal one: the same runs."""
    nominal, model = nominal_and_model
    r = _script().one_draw((nominal, nominal, 3, 40, "ideal", "wide", [], model))
    for key in ("tracking_rms_deg", "overshoot_deg", "settling_s", "hold_ratio"):
        assert r["oracle"][key] == pytest.approx(r["nominal"][key], rel=0, abs=1e-12)


def test_own_body_the_hold_matches_the_model(nominal_and_model):
    """Draw 40 of seed 3 (wide: E x0.78, plate x1.65) is a softer robot: the nominal design's
    hold ratio says so (kappa > 1.2), while the model identified on the draw's own E and plate
    rests at the draw's own hold angle (the hold is static: conductances, supply below the hold
    and valve delay do not move it), so kappa = 1 within 1 %."""
    nominal, model = nominal_and_model
    _, f = rb.draw_config(nominal, 3, 40, "ideal", rb.RANGE_SETS["wide"])
    assert f["youngs_modulus"] < 0.8 and f["plate_mass"] > 1.6  # the case the test is about
    keys = ["youngs_modulus", "plate_mass"]
    r = _script().one_draw((nominal, nominal, 3, 40, "ideal", "wide", keys, model))
    assert r["nominal"]["hold_ratio"] > 1.2
    assert r["oracle"]["hold_ratio"] == pytest.approx(1.0, rel=0, abs=0.01)
