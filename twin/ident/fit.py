"""ARX estimation: least squares by QR on column-scaled regressors, and instrumental variables.

Least squares follows MATLAB ``arx``: one QR factorisation of [Phi | y]; the triangular factor gives
the estimate, the residual norm and the covariance sigma^2 (Phi^T Phi)^-1 without ever forming
Phi^T Phi. The IV option (in the spirit of MATLAB ``iv4``) replaces the measured outputs in the
instruments by the noise-free simulated output of the previous model, which removes the bias
least squares has under coloured noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import lapack, solve_triangular

from controllers.arx_model import ArxModel
from twin.ident._threads import single_blas_thread
from twin.ident.data import IdentData, IdentificationError, Offset, operating_point
from twin.ident.regressors import build_regressors, check_orders, first_target
from twin.ident.simulate import simulate

METHODS = ("ls", "iv")
# Above this condition number of the scaled regression the estimate has no reliable digit.
MAX_CONDITION = 1e13


@dataclass
class FitResult:
    """An estimated model with what is needed to judge it."""

    model: ArxModel
    theta: np.ndarray  # (n + m,) [A_0..A_{n-1}, B_0..B_{m-1}]
    cov: np.ndarray  # (n + m, n + m) parameter covariance
    residuals: np.ndarray  # (rows,) one-step residuals on the estimation rows [y_unit]
    start: int  # first target sample index of the regression
    sigma2: float  # residual variance, dof-corrected [y_unit^2]
    condition: float  # 2-norm condition number of the column-scaled regression
    method: str
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def n_params(self) -> int:
        return int(self.theta.size)

    @property
    def n_rows(self) -> int:
        return int(self.residuals.size)

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.cov), 0.0, None))


# Rows per block of the blocked (TSQR) factorisation. Blocks that stay in cache, factored by
# LAPACK dgeqrf directly, are 2-4x faster than one tall QR (and immune to BLAS thread contention on
# a busy 2-core machine), with the same backward stability.
QR_BLOCK_ROWS = 4096


def _scales(a: np.ndarray) -> np.ndarray:
    """RMS of each column (1 for an all-zero column)."""
    s = np.sqrt(np.einsum("ij,ij->j", a, a) / a.shape[0])
    s[s == 0] = 1.0
    return s


def _condition(r: np.ndarray) -> float:
    sv = np.linalg.svd(r, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")


def _qr_r(a: np.ndarray) -> np.ndarray:
    """Upper-triangular R (p, p) of a = QR for a tall (rows, p) matrix; Q is never formed."""
    rows, p = a.shape
    if rows <= 2 * QR_BLOCK_ROWS:
        return np.linalg.qr(a, mode="r")
    starts = range(0, rows, QR_BLOCK_ROWS)
    stacked = np.zeros((len(starts) * p, p))
    for k, i in enumerate(starts):
        block = a[i : i + QR_BLOCK_ROWS]
        if block.shape[0] < p:
            # Raw rows are as good as a triangular factor for the final stage.
            stacked[k * p : k * p + block.shape[0]] = block
            continue
        qr, _, _, info = lapack.dgeqrf(block)
        if info != 0:
            raise IdentificationError(f"QR factorisation failed (LAPACK info {info})")
        stacked[k * p : (k + 1) * p] = np.triu(qr[:p])
    return np.linalg.qr(stacked, mode="r")


def _ls(aug: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(theta_s, cov_s, sigma2, condition) from the column-scaled [Phi_s | y], in scaled units."""
    rows, p = aug.shape[0], aug.shape[1] - 1
    r_aug = _qr_r(aug)
    r = r_aug[:p, :p]
    cond = _condition(r)
    if not cond < MAX_CONDITION:
        raise IdentificationError(
            f"regression is rank deficient (condition number {cond:.3g}): the input does not"
            " excite the orders asked"
        )
    r_inv = solve_triangular(r, np.eye(p), check_finite=False)
    theta_s = r_inv @ r_aug[:p, p]
    sigma2 = float(r_aug[p, p] ** 2) / (rows - p)
    return theta_s, sigma2 * (r_inv @ r_inv.T), sigma2, cond


def _iv_step(
    phi_s: np.ndarray, target: np.ndarray, z: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """(theta_s, cov_s, sigma2) of the basic IV estimate with instruments ``z`` (shape of phi)."""
    rows, p = phi_s.shape
    zs = z / _scales(z)
    mtx = zs.T @ phi_s
    theta_s = np.linalg.solve(mtx, zs.T @ target)
    res = target - phi_s @ theta_s
    sigma2 = float(res @ res) / (rows - p)
    m_inv = np.linalg.inv(mtx)
    return theta_s, sigma2 * (m_inv @ (zs.T @ zs) @ m_inv.T), sigma2


def _instruments(
    theta: np.ndarray, yd: np.ndarray, vd: np.ndarray, n: int, m: int, delay: int, start: int
) -> tuple[np.ndarray, str]:
    """Instruments: regressors with y replaced by the model's free-run output; for an unstable
    model, by further-delayed inputs (uncorrelated with the noise either way)."""
    model = ArxModel(A=theta[:n], B=theta[n:], dt=1.0, delay=delay)
    if model.is_stable():
        x = simulate(model, vd, yd)
        kind = "simulated output"
    else:
        shift = 1 + delay + m
        x = np.zeros_like(vd)
        x[shift:] = vd[:-shift]
        kind = "delayed input"
    z, _ = build_regressors(x, vd, n, m, delay, start)
    return z, kind


def _stable(theta: np.ndarray, n: int, delay: int) -> bool:
    return ArxModel(A=theta[:n], B=theta[n:], dt=1.0, delay=delay).is_stable()


@single_blas_thread()
def fit_arx(
    data: IdentData,
    n: int,
    m: int,
    delay: int = 0,
    method: str = "ls",
    offset: Offset = "initial",
    start: int | None = None,
    iv_iterations: int = 2,
) -> FitResult:
    """Estimate the ARX model of orders (n, m, delay) from ``data`` (SI: u [Pa], y [rad]).

    ``offset`` picks the operating point (see :func:`operating_point`); ``start`` the first target
    sample (default: the first with all regressors), so that several orders can share rows.
    ``method`` is ``"ls"`` or ``"iv"`` (LS first stage, then ``iv_iterations`` IV refinements).
    """
    check_orders(n, m, delay)
    if method not in METHODS:
        raise IdentificationError(f"method = {method!r}; allowed: {', '.join(METHODS)}")
    y_off, u_off = operating_point(data, offset)
    yd = data.y - y_off
    vd = data.u - u_off
    t0 = first_target(n, m, delay) if start is None else int(start)
    aug, target = build_regressors(yd, vd, n, m, delay, t0, augmented=True)
    p = n + m
    scale = _scales(aug[:, :p])
    aug[:, :p] /= scale
    phi_s = aug[:, :p]
    theta_s, cov_s, sigma2, cond = _ls(aug)
    info: dict[str, Any] = {}
    if method == "iv":
        ls = (theta_s, cov_s, sigma2)
        kinds = []
        for _ in range(max(1, int(iv_iterations))):
            z, kind = _instruments(theta_s / scale, yd, vd, n, m, delay, t0)
            theta_s, cov_s, sigma2 = _iv_step(phi_s, target, z)
            kinds.append(kind)
        info["instruments"] = kinds
        if not _stable(theta_s / scale, n, delay) and _stable(ls[0] / scale, n, delay):
            # IV on weak excitation can leave the unit circle where LS did not: keep LS, say so
            theta_s, cov_s, sigma2 = ls
            info["warning"] = f"IV model (n={n}, m={m}) unstable; the LS estimate is kept"
    residuals = target - phi_s @ theta_s
    theta = theta_s / scale
    cov = cov_s / np.outer(scale, scale)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    model = ArxModel(
        A=theta[:n],
        B=theta[n:],
        dt=data.dt,
        delay=int(delay),
        y_offset=y_off,
        u_offset=u_off,
        A_std=std[:n],
        B_std=std[n:],
        noise_std=float(np.sqrt(sigma2)),
        residual_bound=float(np.max(np.abs(residuals))),
    )
    return FitResult(model, theta, cov, residuals, t0, sigma2, cond, method, info)
