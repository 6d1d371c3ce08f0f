"""Regressors of the paper's ARX form (Khan and Li 2024, eq. 2), in deviation variables:

    y(k+1) = sum_{i<n} A_i y(k-i) + sum_{j<m} B_j v(k-delay-j)

MATLAB orders [na nb nk] = [n, m, delay + 1]. Row r of the regression predicts y(t) for
t = start + r, from y(t-1..t-n) and v(t-1-delay..t-delay-m).
"""

from __future__ import annotations

import numpy as np

from twin.ident.data import IdentificationError


def check_orders(n: int, m: int, delay: int) -> None:
    """Raise :class:`IdentificationError` unless n >= 1, m >= 1, delay >= 0 are integers."""
    for name, v, lo in (("n", n, 1), ("m", m, 1), ("delay", delay, 0)):
        if int(v) != v or v < lo:
            raise IdentificationError(f"order {name} = {v!r}; allowed: integer >= {lo}")


def first_target(n: int, m: int, delay: int) -> int:
    """Index of the first output sample that has all its regressors in the record."""
    return max(n, delay + m)


def required_samples(n: int, m: int, delay: int) -> int:
    """Fewest samples for orders (n, m, delay): one more regression row than parameters, so that
    the residual variance has at least one degree of freedom."""
    return first_target(n, m, delay) + n + m + 1


def build_regressors(
    y: np.ndarray,
    v: np.ndarray,
    n: int,
    m: int,
    delay: int = 0,
    start: int | None = None,
    augmented: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Regression matrix Phi (rows, n + m) and target vector (rows,) for deviation signals y, v.

    ``start`` (default :func:`first_target`) is the first target index; a later common start lets
    several orders be compared on the same rows. With ``augmented`` the matrix has the target as an
    extra last column, [Phi | y], and the returned target is a view of it.
    """
    check_orders(n, m, delay)
    y = np.asarray(y, dtype=float)
    v = np.asarray(v, dtype=float)
    N = y.size
    t0 = first_target(n, m, delay) if start is None else int(start)
    if t0 < first_target(n, m, delay):
        raise IdentificationError(
            f"start = {t0}; orders (n={n}, m={m}, delay={delay}) need start >="
            f" {first_target(n, m, delay)}"
        )
    need = max(required_samples(n, m, delay), t0 + n + m + 1)
    if N < need:
        raise IdentificationError(
            f"{N} samples are too few for orders (n={n}, m={m}, delay={delay});"
            f" need at least {need}"
        )
    rows = N - t0
    # Fortran order: each column is contiguous, which suits LAPACK's QR.
    phi = np.empty((rows, n + m + int(augmented)), order="F")
    for i in range(n):
        phi[:, i] = y[t0 - 1 - i : N - 1 - i]
    for j in range(m):
        lag = 1 + delay + j
        phi[:, n + j] = v[t0 - lag : N - lag]
    if augmented:
        phi[:, n + m] = y[t0:]
        return phi, phi[:, n + m]
    return phi, y[t0:]
