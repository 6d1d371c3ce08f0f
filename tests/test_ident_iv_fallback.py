"""IV on weak (ramp-hold) excitation with coloured noise leaves the unit circle where LS does not:
the fit keeps the LS estimate, says so, and the report carries the warning."""

from __future__ import annotations

import numpy as np

from twin.ident import fit_arx, from_arrays


def _ramp_hold_data(seed: int = 0):
    rng = np.random.default_rng(seed)
    n = 400
    u = np.zeros(n)
    for c in range(4):
        k0 = 10 + c * 100
        u[k0 : k0 + 20] = np.linspace(0.0, 30e3, 20)
        u[k0 + 20 : k0 + 50] = 30e3
    e = np.convolve(rng.normal(0.0, 1e-3, n), np.ones(5) / 5, mode="same")
    y = np.zeros(n)
    for k in range(1, n - 1):
        y[k + 1] = (1.5 * y[k] - 0.7 * y[k - 1] + 2e-6 * u[k] + 1e-6 * u[k - 1]
                    + e[k + 1] - 0.9 * e[k])  # fmt: skip
    return from_arrays(np.arange(n) * 0.02, u, y, dt=0.02)


def test_unstable_iv_falls_back_to_ls_with_a_warning():
    data = _ramp_hold_data()
    iv = fit_arx(data, 3, 3, 0, "iv", offset="none")
    ls = fit_arx(data, 3, 3, 0, "ls", offset="none")
    assert "unstable" in iv.info["warning"]
    assert ls.model.is_stable() and iv.model.is_stable()
    np.testing.assert_allclose(iv.model.A, ls.model.A, rtol=1e-12, atol=0)
    np.testing.assert_allclose(iv.model.B, ls.model.B, rtol=1e-12, atol=0)
