"""What the data determine: standard deviations and correlations from the Jacobian at the optimum.

With one residual channel, cov(z) = s^2 (J^T J)^-1, s^2 = ||r||^2 / (n - p), the residual
variance. With several channels (angle, pressures) weighted by fixed scales, each channel c gets
its own residual variance s_c^2 and the covariance is the sandwich

    cov(z) = H^-1 (sum_c s_c^2 J_c^T J_c) H^-1,   H = J^T J,

which reduces to the formula above for one channel. The covariance is mapped to SI by the
coordinate change (std_v = |dv/dz| std_z). It assumes white residuals: on real data with model
error the stds are a lower bound.

A parameter is *not determined* when its std exceeds |value|, when it is in a pair with
|corr| > ``CORR_LIMIT``, or when J^T J is singular in its direction; such parameters are reported
with ``determined = False`` and a warning, never as if known.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin.calibration.parameters import ParamSpec

CORR_LIMIT = 0.95
RCOND = 1e-12  # eigenvalues of J^T J below RCOND * largest count as zero


@dataclass
class Identifiability:
    keys: list[str]
    values: np.ndarray  # SI
    std: np.ndarray  # SI; inf where the data do not constrain the parameter
    covariance_z: np.ndarray  # (p, p) in normalised coordinates
    correlation: np.ndarray  # (p, p); nan where undefined
    channel_std: dict[str, float]  # residual std per channel (in the residual's scaled units)
    determined: list[bool]
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        def num(x: float) -> float | None:
            return float(x) if np.isfinite(x) else None

        return {
            "keys": self.keys,
            "std": [num(s) for s in self.std],
            "correlation": [[num(c) for c in row] for row in self.correlation],
            "residual_std_per_channel": self.channel_std,
            "determined": dict(zip(self.keys, self.determined, strict=True)),
            "warnings": self.warnings,
        }


def _pinv_sym(h: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """(pseudo-inverse of symmetric PSD h, mask of parameters touching its null space, the
    null-space directions)."""
    lam, v = np.linalg.eigh(h)
    keep = lam > RCOND * max(float(lam.max()), 1e-300)
    inv = (v[:, keep] / lam[keep]) @ v[:, keep].T
    dirs = [v[:, i] for i in np.flatnonzero(~keep)]
    null = np.zeros(len(h), bool)
    for d in dirs:
        null |= np.abs(d) > 1e-6
    return inv, null, dirs


def analyse(
    specs: list[ParamSpec],
    z: np.ndarray,
    residual: np.ndarray,
    jacobian: np.ndarray,
    channels: np.ndarray,
    channel_names: list[str],
) -> Identifiability:
    """Stds, correlations and warnings at the optimum ``z`` (normalised coordinates)."""
    n, p = jacobian.shape
    h = jacobian.T @ jacobian
    h_inv, null, null_dirs = _pinv_sym(h)
    meat = np.zeros((p, p))
    channel_std = {}
    for c, name in enumerate(channel_names):
        rows = channels == c
        n_c = int(rows.sum())
        dof = max(n_c - p * n_c / n, 1.0)
        s2 = float(residual[rows] @ residual[rows]) / dof
        channel_std[name] = float(np.sqrt(s2))
        jc = jacobian[rows]
        meat += s2 * (jc.T @ jc)
    cov = h_inv @ meat @ h_inv
    std_z = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    std_z[null] = np.inf
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std_z, std_z)
    corr[null, :] = np.nan
    corr[:, null] = np.nan
    np.fill_diagonal(corr, 1.0)
    values = np.array([s.to_value(float(zi)) for s, zi in zip(specs, z, strict=True)])
    dvdz = np.array([abs(s.dvalue_dz(float(zi))) for s, zi in zip(specs, z, strict=True)])
    std = std_z * dvdz
    keys = [s.key for s in specs]
    determined = [True] * p
    warnings = []
    for d in null_dirs:
        names = [keys[i] for i in np.flatnonzero(np.abs(d) > 0.1)]
        warnings.append(
            f"{' and '.join(names)}: J^T J is singular along a combination of them; only the"
            " rest is determined"
        )
    for i in range(p):
        if null[i]:
            determined[i] = False
        elif std[i] > abs(values[i]):
            determined[i] = False
            warnings.append(
                f"{keys[i]}: std {std[i]:.3g} exceeds |value| {abs(values[i]):.3g}; not determined"
            )
    for i in range(p):
        for j in range(i + 1, p):
            if np.isfinite(corr[i, j]) and abs(corr[i, j]) > CORR_LIMIT:
                determined[i] = determined[j] = False
                warnings.append(
                    f"{keys[i]} and {keys[j]} correlate {corr[i, j]:+.3f} (|corr| >"
                    f" {CORR_LIMIT}); only a combination is determined"
                )
    if not all(determined) and any(determined):
        # measured: a pair traded along its valley pulled a coupled parameter 4 std off
        warnings.append(
            "the stds of the other parameters are linearised with the undetermined ones free;"
            " for trustworthy values refit without them (fixed at a known value)"
        )
    return Identifiability(keys, values, std, cov, corr, channel_std, determined, warnings)
