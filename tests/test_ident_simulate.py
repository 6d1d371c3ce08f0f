"""Free-run simulation, k-step prediction, fit % and the residual whiteness test."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.arx_model import ArxModel
from twin.ident.data import IdentificationError
from twin.ident.simulate import fit_percent, model_start, predict, simulate
from twin.ident.validate import aic, fpe, whiteness

MODEL = ArxModel(A=[1.6, -0.75, 0.1], B=[2e-6, 1e-6], dt=0.02, delay=1, y_offset=0.03, u_offset=1e3)


def signals(N=400, seed=0):
    rng = np.random.default_rng(seed)
    u = 1e3 + np.repeat(rng.integers(0, 2, N // 4 + 1) * 3e4, 4)[:N]
    y = 0.03 + 0.01 * rng.standard_normal(N)  # measured output: only its first samples matter
    return u.astype(float), y


def hand_free_run(model, u, y):
    A, B, d = model.A, model.B, model.delay
    t0 = max(model.n, d + model.m)
    yd = list(y[:t0] - model.y_offset)
    v = u - model.u_offset
    for t in range(t0, u.size):
        yd.append(
            sum(A[i] * yd[t - 1 - i] for i in range(model.n))
            + sum(B[j] * v[t - 1 - d - j] for j in range(model.m))
        )
    return np.array(yd) + model.y_offset


def hand_one_step(model, u, y):
    A, B, d = model.A, model.B, model.delay
    t0 = max(model.n, d + model.m)
    yd, v = y - model.y_offset, u - model.u_offset
    out = yd.copy()
    for t in range(t0, u.size):
        out[t] = sum(A[i] * yd[t - 1 - i] for i in range(model.n)) + sum(
            B[j] * v[t - 1 - d - j] for j in range(model.m)
        )
    return out + model.y_offset


def test_free_run_equals_hand_recurrence():
    u, y = signals()
    np.testing.assert_allclose(
        simulate(MODEL, u, y), hand_free_run(MODEL, u, y), rtol=0, atol=1e-13
    )


def test_free_run_ignores_later_measurements():
    u, y = signals()
    y2 = y.copy()
    y2[model_start(MODEL) :] += 5.0
    np.testing.assert_array_equal(simulate(MODEL, u, y), simulate(MODEL, u, y2))


def test_one_step_prediction_is_k1():
    u, y = signals()
    np.testing.assert_allclose(predict(MODEL, u, y, 1), hand_one_step(MODEL, u, y), atol=1e-13)


def test_two_step_prediction_by_hand():
    u, y = signals()
    one = hand_one_step(MODEL, u, y)
    A, B, d = MODEL.A, MODEL.B, MODEL.delay
    yd, v, od = y - MODEL.y_offset, u - MODEL.u_offset, one - MODEL.y_offset
    t0 = model_start(MODEL)
    two = predict(MODEL, u, y, 2) - MODEL.y_offset
    for t in range(t0 + 1, u.size):
        # y(t-1) is itself predicted one step ahead, older outputs are measured.
        ref = A[0] * od[t - 1] + sum(A[i] * yd[t - 1 - i] for i in range(1, 3))
        ref += sum(B[j] * v[t - 1 - d - j] for j in range(2))
        assert two[t] == pytest.approx(ref, abs=1e-13)


def test_long_horizon_prediction_is_free_run():
    u, y = signals()
    np.testing.assert_allclose(predict(MODEL, u, y, 10_000), simulate(MODEL, u, y), atol=1e-13)
    np.testing.assert_allclose(
        predict(MODEL, u, y, 150)[-10:], simulate(MODEL, u, y)[-10:], atol=1e-9
    )


def test_fit_percent():
    u, y = signals()
    y_true = simulate(MODEL, u, y)
    assert fit_percent(y_true, simulate(MODEL, u, y_true)) == 100.0
    assert fit_percent(y_true, np.full_like(y_true, y_true.mean())) == pytest.approx(0.0, abs=1e-12)
    yhat = y_true + 0.5 * (y_true - y_true.mean())
    assert fit_percent(y_true, yhat) == pytest.approx(50.0, abs=1e-9)
    assert fit_percent(y_true, np.full_like(y_true, np.inf)) == -np.inf


def test_bad_horizon_and_short_signals():
    u, y = signals()
    with pytest.raises(IdentificationError, match="horizon k = 0"):
        predict(MODEL, u, y, 0)
    with pytest.raises(IdentificationError, match=r"3 samples are too few .* need more than 3"):
        simulate(MODEL, u[:3], y[:3])


def test_white_residuals_pass_and_coloured_fail():
    rng = np.random.default_rng(7)
    n_pass, exceed = 0, 0
    for _ in range(200):
        w = whiteness(rng.standard_normal(2000))
        n_pass += w["white"]
        exceed += len(w["lags_outside"])
        assert w["band"] == pytest.approx(2.58 / np.sqrt(2000))
    # Per lag the 99 % band is exceeded 1 % of the time; all 25 lags inside about 0.99^25 = 78 %.
    assert 0.004 <= exceed / (200 * 25) <= 0.02
    assert 0.65 <= n_pass / 200 <= 0.9
    e = rng.standard_normal(2000)
    coloured = np.convolve(e, [1.0, 0.8, 0.6, 0.4], mode="same")
    w = whiteness(coloured)
    assert not w["white"]
    assert w["lags_outside"][:3] == [1, 2, 3]
    assert w["ljung_box_p"] < 1e-6


def test_fpe_and_aic_formulas():
    assert fpe(2.0, 100, 5) == pytest.approx(2.0 * 1.05 / 0.95)
    assert aic(2.0, 100, 5) == pytest.approx(100 * np.log(2.0) + 10 + 100 * (np.log(2 * np.pi) + 1))
