"""ARX estimation against independent references: exact recovery, a normal-equations solve,
coverage of the reported standard deviations, and IV under coloured noise."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from twin.ident.data import IdentificationError, from_arrays
from twin.ident.fit import fit_arx


def arx_recurrence(A, B, delay, u, e=None, y0=0.0):
    """Hand-written y(k+1) = sum A_i y(k-i) + sum B_j u(k-delay-j) + e(k+1), zero history."""
    N = u.size
    y = np.full(N, y0, dtype=float)
    for t in range(1, N):
        acc = 0.0
        for i, a in enumerate(A):
            if t - 1 - i >= 0:
                acc += a * y[t - 1 - i]
        for j, b in enumerate(B):
            if t - 1 - delay - j >= 0:
                acc += b * u[t - 1 - delay - j]
        y[t] = acc + (0.0 if e is None else e[t])
    return y


def arx_lfilter(A, B, delay, u, e=None):
    """The same recurrence through scipy.signal.lfilter (for speed in the many-trial test)."""
    a = np.concatenate(([1.0], -np.asarray(A)))
    b = np.concatenate((np.zeros(1 + delay), B))
    y = lfilter(b, a, u)
    return y if e is None else y + lfilter([1.0], a, np.concatenate(([0.0], e[1:])))


def prbs(N, rng, hold=3, lo=5e3, hi=35e3):
    """Random binary pressure [Pa] held for ``hold`` samples."""
    bits = rng.integers(0, 2, N // hold + 1)
    return np.repeat(np.where(bits > 0, hi, lo), hold)[:N].astype(float)


def stable_A(poles):
    return -np.real(np.poly(poles))[1:]


CASES = [
    (stable_A([0.9]), [2e-6], 0),
    (stable_A([0.95, 0.6]), [3e-6, -1e-6, 2e-6], 1),
    (stable_A([0.9 * np.exp(0.3j), 0.9 * np.exp(-0.3j), 0.5]), [2e-6, 1e-6], 2),
    (stable_A([0.8 * np.exp(0.2j), 0.8 * np.exp(-0.2j), 0.7, 0.3]), [1e-6, 2e-6, -5e-7, 3e-7], 3),
]


@pytest.mark.parametrize(("A", "B", "delay"), CASES)
def test_noiseless_coefficients_recovered(A, B, delay):
    rng = np.random.default_rng(1)
    u = prbs(3000, rng)
    y = arx_recurrence(A, B, delay, u)
    fit = fit_arx(from_arrays(None, u, y, dt=0.02), len(A), len(B), delay, offset=None)
    np.testing.assert_allclose(fit.model.A, A, rtol=1e-9, atol=0)
    np.testing.assert_allclose(fit.model.B, B, rtol=1e-9, atol=0)
    assert fit.model.matlab_orders == (len(A), len(B), delay + 1)


def reference_regressors(y, u, n, m, delay):
    """Row for target t: [y(t-1)..y(t-n), u(t-1-delay)..u(t-delay-m)], t from max(n, delay+m)."""
    t0 = max(n, delay + m)
    rows = []
    for t in range(t0, y.size):
        rows.append([y[t - 1 - i] for i in range(n)] + [u[t - 1 - delay - j] for j in range(m)])
    return np.array(rows), y[t0:]


def test_lfilter_generator_matches_recurrence():
    rng = np.random.default_rng(0)
    A, B, delay = CASES[3]
    u = prbs(300, rng)
    e = rng.standard_normal(300)
    np.testing.assert_allclose(
        arx_lfilter(A, B, delay, u, e), arx_recurrence(A, B, delay, u, e), rtol=1e-12, atol=1e-12
    )


def test_agrees_with_normal_equations_reference():
    rng = np.random.default_rng(2)
    A, B, delay = CASES[2]
    u = prbs(4000, rng)
    y = arx_recurrence(A, B, delay, u, e=1e-4 * rng.standard_normal(u.size))
    fit = fit_arx(from_arrays(None, u, y, dt=0.02), 3, 2, delay, offset=None)
    phi, target = reference_regressors(y, u, 3, 2, delay)
    # Scale columns only to keep the reference's normal equations well conditioned.
    s = np.sqrt(np.mean(phi**2, axis=0))
    ps = phi / s
    theta = np.linalg.solve(ps.T @ ps, ps.T @ target) / s
    res = target - phi @ theta
    sigma2 = res @ res / (res.size - 5)
    std = np.sqrt(np.diag(sigma2 * np.linalg.inv(ps.T @ ps)) / s**2)
    np.testing.assert_allclose(fit.theta, theta, rtol=1e-10, atol=0)
    np.testing.assert_allclose(fit.std, std, rtol=1e-8, atol=0)
    np.testing.assert_allclose(fit.residuals, res, rtol=0, atol=1e-12)
    assert fit.model.noise_std == pytest.approx(np.sqrt(sigma2), rel=1e-8)
    assert fit.model.residual_bound == pytest.approx(np.max(np.abs(res)), rel=1e-8)


def test_three_sigma_bands_cover_true_coefficients_at_40db():
    A, B, delay = CASES[1]
    true = np.concatenate((A, B))
    rng = np.random.default_rng(3)
    covered = 0
    z2 = []
    for _ in range(100):
        u = prbs(1500, rng)
        clean = arx_lfilter(A, B, delay, u)
        sd = np.std(clean) / 10 ** (40 / 20)  # 40 dB SNR, as equation noise
        y = arx_lfilter(A, B, delay, u, e=sd * rng.standard_normal(u.size))
        fit = fit_arx(from_arrays(None, u, y, dt=0.02), 2, 3, delay, offset=None)
        z = (fit.theta - true) / fit.std
        covered += bool(np.all(np.abs(z) <= 3.0))
        z2.append(z**2)
    print(f"covered {covered}/100, mean z^2 {np.mean(z2):.3f}")
    assert covered >= 95
    # The bands must not be inflated either: normalised errors have unit variance.
    assert 0.75 <= float(np.mean(z2)) <= 1.3


def test_iv_beats_ls_under_coloured_noise():
    A, B, delay = CASES[1]
    true = np.concatenate((A, B))
    rng = np.random.default_rng(4)
    u = prbs(20000, rng)
    clean = arx_recurrence(A, B, delay, u)
    w = np.zeros(u.size)
    white = rng.standard_normal(u.size)
    for k in range(1, u.size):
        w[k] = 0.9 * w[k - 1] + white[k]
    y = clean + 0.1 * np.std(clean) * w / np.std(w)
    data = from_arrays(None, u, y, dt=0.02)
    err_ls = np.linalg.norm(fit_arx(data, 2, 3, delay, "ls", None).theta[:2] - true[:2])
    iv = fit_arx(data, 2, 3, delay, "iv", None)
    err_iv = np.linalg.norm(iv.theta[:2] - true[:2])
    assert err_iv < 0.2 * err_ls
    assert iv.info["instruments"][-1] == "simulated output"
    np.testing.assert_allclose(iv.model.dc_gain(), np.sum(B) / (1 - np.sum(A)), rtol=0.05)


def test_offsets_are_recorded_and_subtracted():
    rng = np.random.default_rng(5)
    A, B, delay = CASES[0]
    u = np.concatenate((np.zeros(20), prbs(2000, rng)))
    y = arx_recurrence(A, B, delay, u)
    y_off, u_off = 0.05, 2e3
    fit = fit_arx(from_arrays(None, u + u_off, y + y_off, dt=0.02), 1, 1, 0)
    assert fit.model.y_offset == pytest.approx(y_off, abs=1e-15)
    assert fit.model.u_offset == pytest.approx(u_off, abs=1e-9)
    np.testing.assert_allclose(fit.model.A, A, rtol=1e-9)


def test_rank_deficient_input_is_reported():
    u = np.full(500, 1e4)
    y = np.zeros(500)
    with pytest.raises(IdentificationError, match="rank deficient"):
        fit_arx(from_arrays(None, u, y, dt=0.02), 2, 2, 0, offset=None)


def test_too_few_samples_names_the_need():
    u = np.arange(8.0)
    with pytest.raises(IdentificationError, match=r"8 samples .* need at least 11$"):
        fit_arx(from_arrays(None, u, u, dt=0.02), 3, 3, 1, offset=None)
