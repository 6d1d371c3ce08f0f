"""What the twin's structure leaves out: its effect on the estimates (consider analysis) and a
check of the residuals (whiteness, cross-correlation with the input).

**Consider covariance** (Schmidt's "consider parameters", as in orbit determination). A robot
is never the twin's structure: its chambers differ in area, radius and wall stiffness, its body
is a continuum (the twin has ``n_segments`` rigid disks), it shears, its sensor has a bias.
These are not fitted (the paper's one-chamber experiment cannot separate most of them from E,
the damping and the mass) but each shifts the estimates. At the optimum z the shift that a
deviation c of such a quantity causes is, to first order,

    dz/dc = -H^-1 J^T dr/dc,     H = J^T J,

with dr/dc the change of the residual when the twin is built with c (one twin run per
quantity, at the fitted values). With prior standard deviations sigma_c for the quantities
(``CONSIDER``: what a cast silicone robot plausibly deviates by; the structure changes count
with their whole effect) the estimates carry the covariance

    cov_s = sum_c (dz/dc sigma_c)(dz/dc sigma_c)^T

beside the noise's. The reported 95 % interval uses cov_r + cov_s (cov_r: the cluster-robust
sandwich, ``identifiability``), normal quantile. It covers the robot's value when its
deviations are of the stated sizes; when they are larger, the structure check says so.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from twin.physics.config import TwinConfig
from twin.physics.consider import ConsiderPriors
from twin.plant import N_CHAMBERS

# (name, sigma in the quantity's unit, how a +1 sigma twin is built from the fitted one)
Builder = Callable[[TwinConfig], TwinConfig]


def _body(cfg: TwinConfig, **kw: object) -> TwinConfig:
    return dataclasses.replace(cfg, body=dataclasses.replace(cfg.body, **kw))


def _chamber(field: str, i: int, sigma: float) -> Builder:
    def build(cfg: TwinConfig) -> TwinConfig:
        dev = list(getattr(cfg.body, field))
        dev[i] += sigma
        return _body(cfg, **{field: tuple(dev)})

    return build


def _segments(cfg: TwinConfig) -> TwinConfig:
    n = 2 * cfg.body.n_segments  # halving the disks: the continuum's side of the twin
    sim = dataclasses.replace(cfg.sim, physics_dt_s=min(cfg.sim.physics_dt_s, 0.0005))
    return dataclasses.replace(cfg, body=dataclasses.replace(cfg.body, n_segments=n), sim=sim)


def _shear(cfg: TwinConfig) -> TwinConfig:
    return _body(cfg, shear=not cfg.body.shear)


@dataclass(frozen=True)
class Consider:
    name: str
    sigma: str  # for people: the prior deviation
    build: Builder | None  # None: analytic (the bias: a constant on the angle)


def consider_terms(chambers: list[int], priors: ConsiderPriors | None = None) -> list[Consider]:
    """The quantities considered for an experiment driving ``chambers`` (each chamber's
    deviations for the driven ones and their neighbours; the others are passive walls), with
    the prior sizes of ``priors`` (default ``ConsiderPriors()``); a zero prior leaves its
    terms out."""
    pr = priors or ConsiderPriors()
    near = sorted({(c + d) % N_CHAMBERS for c in chambers for d in (-1, 0, 1)})
    per_chamber = [
        ("chamber_area_deviation", pr.area_sigma),
        ("chamber_radius_deviation", pr.radius_sigma),
        ("wall_stiffness_deviation", pr.wall_sigma),
    ]
    out = []
    for i in near:
        for field, sigma in per_chamber:
            if sigma > 0:
                out.append(Consider(f"body.{field}[{i}]", f"{sigma:g}", _chamber(field, i, sigma)))
    if pr.segments:
        out.append(Consider("body.n_segments x2", "the whole change", _segments))
    if pr.shear:
        out.append(Consider("body.shear toggled", "the whole change", _shear))
    if pr.bias_sigma_rad > 0:
        out.append(Consider("sensor.bias_rad", f"{pr.bias_sigma_rad:.4g} rad", None))
    return out


# white / independent unless p < P_LIMIT: a magnitude sensor rectifies its noise near 0 deg,
# which colours even a right twin's residual a little (p = 0.004 on one of three same-model logs)
P_LIMIT = 0.001


def residual_whiteness(r: np.ndarray, u: np.ndarray, max_lag: int = 25) -> dict[str, object]:
    """MATLAB ``resid``-style checks of the angle residual ``r`` against the input ``u`` (same
    length): Ljung-Box portmanteau of r's autocorrelation at lags 1..max_lag (chi2, max_lag dof)
    and of its cross-correlation with u at lags -max_lag..max_lag (chi2, 2 max_lag + 1 dof);
    white / independent when p >= ``P_LIMIT``. Also the largest |correlation| and the 99 % band
    2.58 / sqrt(N) of one lag."""
    from scipy.stats import chi2

    n = r.size
    r = r - r.mean()
    u = u - u.mean()
    sr, su = float(np.sqrt(r @ r)), float(np.sqrt(u @ u))
    lags = min(max_lag, max(1, n // 4))
    if sr == 0 or n < 8:
        acf = np.zeros(lags)
        ccf = np.zeros(2 * lags + 1)
    else:
        acf = np.correlate(r, r, "full")[n : n + lags] / (sr * sr)
        full = np.correlate(r, u, "full") / (sr * su) if su else np.zeros(2 * n - 1)
        ccf = full[n - 1 - lags : n + lags]
    k = np.arange(1, lags + 1)
    q_auto = float(n * (n + 2) * np.sum(acf**2 / (n - k)))
    q_cross = float(n * np.sum(ccf**2))
    p_auto = float(chi2.sf(q_auto, lags))
    p_cross = float(chi2.sf(q_cross, 2 * lags + 1))
    return {
        "autocorr_max": float(np.max(np.abs(acf))),
        "crosscorr_max": float(np.max(np.abs(ccf))),
        "band_99": 2.58 / math.sqrt(max(n, 1)),
        "lags": lags,
        "p_white": p_auto,
        "p_independent": p_cross,
        "white": p_auto >= P_LIMIT,
        "independent": p_cross >= P_LIMIT,
    }


def structure_advice(check: dict[str, object]) -> str | None:
    """One line when the residual check fails, naming what to try; None when it passes."""
    if check["white"] and check["independent"]:
        return None
    what = []
    if not check["white"]:
        what.append(f"coloured (|autocorrelation| up to {check['autocorr_max']:.2f})")
    if not check["independent"]:
        what.append(f"follows the input (|cross-correlation| up to {check['crosscorr_max']:.2f})")
    return (
        f"structure check: the angle residual is {' and '.join(what)}, against a 99 % band of"
        f" {check['band_99']:.2f}: the twin misses something the log shows; try"
        " `twin calibrate --structure` (twice the segments, shear, chamber asymmetry, a"
        " parameter left fixed)"
    )


def _aliased(term: Consider, fitted: set[str]) -> bool:
    """Fitted chamber area deviations stand for each chamber's bend gain relative to the
    reference chamber(s) whose areas are not fitted: the logs see the moment p A r over the
    wall's stiffness in that direction, so a chamber's radius and wall deviations alias its
    area (measured, docs/calibration.md), and the reference's scale goes with E. None of these
    is considered beside them; the segments, the shear and the sensor bias still are."""
    if not any(k.startswith("body.chamber_area_deviation[") for k in fitted):
        return False
    return term.name.startswith(
        ("body.chamber_radius_deviation[", "body.chamber_area_deviation[",
         "body.wall_stiffness_deviation[")
    )  # fmt: skip


def consider_shifts(
    objective, fr, twin_values: dict[str, float], priors: ConsiderPriors | None = None
) -> dict[str, np.ndarray]:
    """dz per +1 sigma of each ``consider_terms`` quantity at the fit ``fr`` (normalised
    coordinates), one twin run per quantity and log (``Objective`` or ``MultiObjective``,
    ``FitResult`` of ``fit``), sigma from ``priors``. Quantities that are fitted (an indexed
    key) are left out."""
    pr = priors or ConsiderPriors()
    from twin.calibration.fit import run_configs
    from twin.calibration.identifiability import _pinv_sym

    parts = getattr(objective, "parts", [objective])
    fitted = {s.key for s in objective.specs}
    driven = sorted({c for o in parts for c in (o.rp.log.driven_chambers() or [o.rp.log.chamber])})
    terms = consider_terms(driven, pr)
    terms = [t for t in terms if t.name not in fitted and not _aliased(t, fitted)]
    h_inv = _pinv_sym(fr.jacobian.T @ fr.jacobian)[0]
    jt = fr.jacobian.T
    lat = parts[0]._latency(fr.z)
    drs: dict[str, list[np.ndarray]] = {t.name: [] for t in terms}
    offset = 0
    for o in parts:
        r0 = fr.residual[offset : offset + o.channels.size]
        offset += o.channels.size
        base = o.rp.config(twin_values)
        built = [t for t in terms if t.build is not None]
        outs = run_configs(o.rp, [t.build(base) for t in built], o.split - 1)  # type: ignore[misc]
        for t, out in zip(built, outs, strict=True):
            drs[t.name].append(o._residual(out, lat)[0] - r0)
        bias = np.zeros_like(r0)
        bias[: o.rows.size] = pr.bias_sigma_rad / o.y_scale  # a constant on the angle channel
        if "sensor.bias_rad" in drs:
            drs["sensor.bias_rad"].append(bias)
    return {k: -h_inv @ (jt @ np.concatenate(v)) for k, v in drs.items()}
