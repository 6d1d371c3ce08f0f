"""Order selection on held-out data, the report table/dict, and the model file round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.signal import lfilter

from controllers.arx_model import ArxModel
from twin.ident.data import IdentificationError, from_arrays, split
from twin.ident.report import format_table, identification_dict, selected_model
from twin.ident.select import _choose, grid_search, parse_range


def known_system(n_poles, B, N=6000, noise_db=None, seed=0, delay=0):
    poles = {
        2: [0.9 * np.exp(0.25j), 0.9 * np.exp(-0.25j)],
        3: [0.92 * np.exp(0.3j), 0.92 * np.exp(-0.3j), 0.6],
    }[n_poles]
    A = -np.real(np.poly(poles))[1:]
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.integers(0, 2, N // 3 + 1) * 3e4 + 5e3, 3)[:N].astype(float)
    y = lfilter(np.concatenate((np.zeros(1 + delay), B)), np.concatenate(([1.0], -A)), u)
    if noise_db is not None:
        e = np.std(y) / 10 ** (noise_db / 20) * rng.standard_normal(N)
        y = y + lfilter([1.0], np.concatenate(([1.0], -A)), e)
    return A, np.asarray(B), from_arrays(None, u, y, dt=0.02)


@pytest.mark.parametrize(
    ("n_poles", "B", "noise_db"),
    [(3, [2e-6, 1e-6], None), (3, [2e-6, 1e-6], 50.0), (2, [1e-6, 1.5e-6, -5e-7], 50.0)],
)
def test_selection_recovers_true_order(n_poles, B, noise_db):
    A, B, data = known_system(n_poles, B, noise_db=noise_db)
    est, val = split(data, 0.3)
    sel = grid_search(est, val, range(1, 7), range(1, 7), 0, "ls", None, for_control=False)
    best = sel.best_row
    assert (best["n"], best["m"]) == (len(A), len(B))
    assert best["stable"]
    assert len(sel.candidates) == 36
    assert sum(r["selected"] for r in sel.candidates) == 1
    np.testing.assert_allclose(sel.best.model.A, A, rtol=1e-2 if noise_db else 1e-9)


def test_for_control_a_non_minimum_phase_system_gets_a_model_the_smc_takes():
    # B(z) = 1e-6 z^2 + 1.5e-6 z - 5e-7: zeros 0.28 and -1.78 (outside the unit circle)
    _, B, data = known_system(2, [1e-6, 1.5e-6, -5e-7], noise_db=50.0)
    assert np.max(np.abs(np.roots(B))) > 1.0
    est, val = split(data, 0.3)
    sel = grid_search(est, val, range(1, 7), range(1, 7), 0, "ls", None)
    best = sel.best_row
    assert best["stable"] and best["minimum_phase"]
    assert np.max(np.abs(np.roots(sel.best.model.B))) < 1.0 if sel.best.model.m > 1 else True
    from controllers.impedance import ImpedanceSpec
    from controllers.smc import SmcController

    SmcController(sel.best.model, ImpedanceSpec(m=1.0, b=20.0, k_bar=500.0), dt=0.02)  # accepted
    assert "minimum-phase" in sel.rule and "best stable candidate of any kind" in sel.rule


def test_report_table_json_and_model_round_trip(tmp_path):
    _, _, data = known_system(3, [2e-6, 1e-6], noise_db=40.0, seed=1)
    est, val = split(data, 0.3)
    sel = grid_search(est, val, range(1, 4), range(1, 4), 0, "ls", None)
    table = format_table(sel)
    lines = table.splitlines()
    assert len(lines) == 2 + 9 + 2
    assert "free-run" in lines[-1]
    assert sum(line.startswith("*") for line in lines) == 1
    assert "free val" in lines[0] and "1st val" in lines[0]
    d = identification_dict(sel, est, val, {"test": True})
    text = json.dumps(d, allow_nan=False)  # strict JSON: no NaN/inf anywhere
    assert json.loads(text)["selected"]["n"] == sel.best_row["n"]
    row = d["selected"]
    assert row["whiteness"]["lags"] == 25
    assert row["B0_significant"] == (abs(row["B0"]) > 3 * row["B0_std"])
    assert row["fit_free_run_val_pct"] > 80.0
    model = selected_model(sel, est, val, {"test": True})
    path = model.save(tmp_path / "arx_model.json")
    back = ArxModel.load(path)
    np.testing.assert_array_equal(back.A, model.A)
    np.testing.assert_array_equal(back.B, model.B)
    np.testing.assert_array_equal(back.A_std, model.A_std)
    assert back.meta == json.loads(json.dumps(model.meta))
    rep = back.meta["identification"]["report"]
    assert rep["fit_free_run_val_pct"] == pytest.approx(row["fit_free_run_val_pct"])
    assert back.residual_bound == pytest.approx(float(np.max(np.abs(sel.best.residuals))))
    assert back.noise_std == pytest.approx(np.sqrt(sel.best.sigma2))


def _row(n, m, fit, stable):
    return {"n": n, "m": m, "n_params": n + m, "fit_free_run_val_pct": fit, "stable": stable}


def test_rule_prefers_stable_then_fewest_parameters_within_tolerance():
    rows = [
        _row(4, 4, 99.0, False),  # best fit but unstable: never preferred over stable ones
        _row(3, 3, 97.0, True),
        _row(3, 2, 96.7, True),  # within 0.5 points of the best stable, fewer parameters
        _row(2, 2, 95.0, True),  # too far below
    ]
    sel = _choose(rows, [None] * 4, 0.5, True)
    assert sel.index == 2
    assert not sel.warnings
    sel = _choose([_row(2, 2, 90.0, False), _row(1, 1, 80.0, False)], [None] * 2, 0.5, True)
    assert sel.index == 0
    assert "no candidate is stable" in sel.warnings[0]


def test_split_by_whole_cycles():
    data = from_arrays(
        None, np.zeros(1000), np.zeros(1000), dt=0.02, cycle_starts=np.arange(10) * 100
    )
    est, val = split(data, 0.3)
    assert (len(est), len(val)) == (700, 300)
    assert val.cycle_starts.tolist() == [0, 100, 200]
    with pytest.raises(IdentificationError, match=r"validation fraction = 1\.5"):
        split(data, 1.5)


def test_parse_range_and_grid_errors():
    assert parse_range("1-6") == [1, 2, 3, 4, 5, 6]
    assert parse_range("3") == [3]
    assert parse_range("1,3,5") == [1, 3, 5]
    with pytest.raises(IdentificationError, match="order range '6-1'"):
        parse_range("6-1")
    _, _, data = known_system(3, [2e-6], N=15)
    with pytest.raises(IdentificationError, match=r"too few .* need at least \d+$"):
        grid_search(data, None, range(1, 7), range(1, 7))


def test_for_control_a_negative_or_insignificant_b0_is_not_selected():
    # the calibrated twin's grid once selected B0 = -6.9e-11: the SMC refuses B0 <= 0
    rows = [
        {**_row(2, 1, 98.2, True), "B": [-6.9e-11], "B0": -6.9e-11, "B0_significant": True},
        {**_row(2, 3, 98.0, True), "B": [1e-6, 1e-7, 1e-8], "B0": 1e-6, "B0_significant": False},
        {**_row(3, 2, 97.9, True), "B": [2e-6, 1e-6], "B0": 2e-6, "B0_significant": True},
    ]
    sel = _choose(rows, [None] * 3, 0.5, True)
    assert sel.index == 2 and "B0 > 0" in sel.rule
    assert _choose(rows, [None] * 3, 0.5, True, for_control=False).index == 0
