"""What the data determine: standard deviations and correlations from the Jacobian at the optimum.

With one residual channel, cov(z) = s^2 (J^T J)^-1, s^2 = ||r||^2 / (n - p), the residual
variance. With several channels (angle, pressures) weighted by fixed scales, each channel c gets
its own residual variance s_c^2 and the covariance is the sandwich

    cov(z) = H^-1 (sum_c s_c^2 J_c^T J_c) H^-1,   H = J^T J,

which reduces to the formula above for one channel. The covariance is mapped to SI by the
coordinate change (std_v = |dv/dz| std_z). It assumes white residuals: on real data with model
error the stds are a lower bound.

Beside it, a covariance that holds when the residuals are coloured (model error: a robot the twin
cannot represent exactly leaves a residual that repeats with the input): the cluster-robust
sandwich (Liang and Zeger 1986) over the log's *phase blocks*, the stretches between two changes
of the driven chambers' valve states (inflate, hold, exhaust of each cycle),

    cov_r(z) = H^-1 (G / (G - 1) sum_b g_b g_b^T) H^-1,   g_b = sum_{rows of block b} J_i^T r_i,

which needs no model of the residuals' correlation within a block and measures how strongly the
phases pull the parameters apart: a twin of the wrong structure fits the inflation with one E and
the free vibration with another, and their disagreement is what its error is made of. The 95 %
interval is value +- t(0.975, G - 1) std_r, in the fitted coordinate (log parameters: a
multiplicative interval).

A parameter is *not determined* when its std exceeds its scale, when it is in a pair with
|corr| > ``CORR_LIMIT``, or when J^T J is singular in its direction; such parameters are reported
with ``determined = False`` and a warning, never as if known. The scale of a positive magnitude
(a log parameter) is its value (std_z > 1); that of a linear parameter, whose true value may be
0 (a symmetric robot's chamber deviations, a zero latency), does not depend on the estimate:
``parameters.std_scale`` (a deviation's prior sigma, a time's start or a quarter period). An
estimate near 0 with a std well inside its scale is determined: it says "no deviation".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.stats import t as student_t

from twin.calibration.parameters import ParamSpec, std_scale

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
    std_robust: np.ndarray | None = None  # SI, cluster-robust over the phase blocks
    interval_95: list[tuple[float, float]] = field(default_factory=list)  # SI, robust
    blocks: int = 0  # clusters G of the robust covariance
    covariance_robust_z: np.ndarray | None = None
    std_structure: np.ndarray | None = None  # SI, consider covariance of the structure
    structure_terms: dict[str, list[float]] = field(default_factory=dict)  # shift per +1 sigma
    covariance_interval_z: np.ndarray | None = None  # what the intervals use (normalised)
    consider_priors: dict[str, float | bool] | None = None  # SI, the ConsiderPriors used

    METHOD = (
        "cluster-robust sandwich over the log's phase blocks (between valve changes of the driven"
        " chambers), G/(G-1) corrected, Student t with G-1 dof"
    )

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
            "robust": {
                "method": self.METHOD,
                "blocks": self.blocks,
                "std": None if self.std_robust is None else [num(x) for x in self.std_robust],
                "interval_95": [[num(a), num(b)] for a, b in self.interval_95],
                "std_structure": None
                if self.std_structure is None
                else [num(x) for x in self.std_structure],
                "structure_shift_per_sigma": self.structure_terms,
            },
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
    blocks: np.ndarray | None = None,
    scales: list[float | None] | None = None,
) -> Identifiability:
    """Stds, correlations and warnings at the optimum ``z`` (normalised coordinates);
    ``blocks`` (the block id of each residual row) adds the cluster-robust covariance and the
    intervals. ``scales`` [SI]: each parameter's ``parameters.std_scale`` (default: with the
    default priors); None judges that std on |value|."""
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
    scale = list(scales) if scales is not None else [std_scale(s) for s in specs]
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
        elif std[i] > (abs(values[i]) if scale[i] is None else scale[i]):
            determined[i] = False
            what = (
                f"|value| {abs(values[i]):.3g}" if scale[i] is None else f"its scale {scale[i]:.3g}"
            )
            warnings.append(f"{keys[i]}: std {std[i]:.3g} exceeds {what}; not determined")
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
    out = Identifiability(keys, values, std, cov, corr, channel_std, determined, warnings)
    if blocks is not None:
        robust(out, specs, z, residual, jacobian, np.asarray(blocks), h_inv, null)
    return out


def robust(
    ident: Identifiability,
    specs: list[ParamSpec],
    z: np.ndarray,
    residual: np.ndarray,
    jacobian: np.ndarray,
    blocks: np.ndarray,
    h_inv: np.ndarray,
    null: np.ndarray,
) -> None:
    """Fill ``ident``'s robust std and 95 % intervals (see the module docstring)."""
    _, block = np.unique(blocks, return_inverse=True)
    g_count = int(block.max()) + 1 if blocks.size else 0
    scores = jacobian * residual[:, None]
    per_block = np.zeros((g_count, jacobian.shape[1]))
    np.add.at(per_block, block, scores)
    if g_count < 2:
        return
    meat = per_block.T @ per_block * (g_count / (g_count - 1))
    cov = h_inv @ meat @ h_inv
    sz = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    sz[null] = np.inf
    dvdz = np.array([abs(s.dvalue_dz(float(zi))) for s, zi in zip(specs, z, strict=True)])
    ident.std_robust = sz * dvdz
    ident.covariance_robust_z = cov
    ident.blocks = g_count
    set_intervals(ident, specs, z, cov)


def set_intervals(
    ident: Identifiability, specs: list[ParamSpec], z: np.ndarray, cov_z: np.ndarray
) -> None:
    """95 % intervals from ``cov_z`` (normalised coordinates): z +- t(0.975, G - 1) std, mapped
    to SI (log parameters: multiplicative), clipped to the search box."""
    q = float(student_t.ppf(0.975, max(ident.blocks - 1, 1)))
    ident.covariance_interval_z = cov_z
    sz = np.sqrt(np.clip(np.diag(cov_z), 0.0, None))
    if ident.std_robust is not None:
        sz[~np.isfinite(ident.std_robust)] = np.inf
    ident.interval_95 = []
    for s, zi, si in zip(specs, z, sz, strict=True):
        lo, hi = s.z_bounds
        if not np.isfinite(si):
            ident.interval_95.append((s.lower, s.upper))
            continue
        a, b = max(zi - q * si, lo), min(zi + q * si, hi)
        ident.interval_95.append((s.to_value(float(a)), s.to_value(float(b))))
