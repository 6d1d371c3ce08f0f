"""Ziegler-Nichols tuning of the sigma-form PID (eq. 17) and an ultimate-gain experiment driver.

Classic closed-loop ZN rule from the ultimate gain Ku [Pa/rad] and period Tu [s]::

    Kp = 0.6 Ku,   Ti = Tu / 2,   Td = Tu / 8
    u = Kp (e + Td de/dt + (1/Ti) int e) = Kp Td (de/dt + e / Td + int e / (Ti Td))

so in the sigma form of ``controllers.pid``: gain = Kp Td [Pa/(rad/s)], k1 = 1/Td [1/s],
k2 = 1/(Ti Td) [1/s^2].

``find_ultimate_gain(run_p_loop, dt, ...)`` finds Ku and Tu experimentally: ``run_p_loop(K)``
runs the closed loop with the proportional gain K and returns the output time series sampled
every ``dt`` [s]. ``analyse_oscillation`` decides whether a run oscillates at all and how its
amplitude changes per period: cycles are counted by a Schmitt trigger whose threshold sits
above the measurement noise (estimated from the record itself) and above a small fraction of
the excitation, and they must be several with consistent periods - so a noisy sensor cannot pass
for an oscillation and a settled loop's wiggle cannot either. A scan of ``gains_to_try`` (or a
doubling search from ``k_start``) brackets the change from decaying to not decaying; bisection
narrows it to ``gain_rtol``. When no gain oscillates, ``UltimateGainError`` says so instead of
returning a gain (ZN refused rather than tuned on noise). Tu is the mean period of the cycles at
Ku.
Imports numpy and the standard library only.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from controllers.base import ControllerError, ParameterError, check_dt, check_range
from controllers.pid import PidParams


class UltimateGainError(ControllerError):
    """The experiment could not bracket or identify a sustained oscillation."""


@dataclass(frozen=True)
class ZnGains:
    """Classic ZN PID gains (parallel form)."""

    kp: float  # proportional gain [Pa/rad]
    ti_s: float  # integral time [s]
    td_s: float  # derivative time [s]

    def __post_init__(self) -> None:
        check_range("kp", self.kp, 0.0, math.inf, "Pa/rad", lo_open=True)
        check_range("ti_s", self.ti_s, 0.0, math.inf, "s", lo_open=True)
        check_range("td_s", self.td_s, 0.0, math.inf, "s", lo_open=True)

    def sigma_form(self) -> tuple[float, float, float]:
        """(gain [Pa/(rad/s)], k1 [1/s], k2 [1/s^2]) = (Kp Td, 1/Td, 1/(Ti Td))."""
        return self.kp * self.td_s, 1.0 / self.td_s, 1.0 / (self.ti_s * self.td_s)

    def pid_params(self, dt: float, **overrides: object) -> PidParams:
        """``PidParams`` with these gains; other fields (deadband, limits, ...) from overrides."""
        gain, k1, k2 = self.sigma_form()
        return PidParams(dt=dt, k1=k1, k2=k2, gain_pa_per_rad_s=gain, **overrides)  # type: ignore[arg-type]


# Ziegler-Nichols family of closed-loop rules: (Kp / Ku, Ti / Tu, Td / Tu)
ZN_RULES: dict[str, tuple[float, float, float]] = {
    "classic": (0.6, 0.5, 0.125),  # Ziegler and Nichols 1942: quarter-amplitude decay
    "some-overshoot": (0.33, 0.5, 1.0 / 3.0),  # the "some overshoot" variant
    "no-overshoot": (0.2, 0.5, 1.0 / 3.0),  # the "no overshoot" variant
}


def zn_gains(ku: float, tu_s: float, rule: str = "classic") -> ZnGains:
    """ZN PID from Ku [Pa/rad] and Tu [s]: classic Kp = 0.6 Ku, Ti = Tu/2, Td = Tu/8, or another
    rule of ``ZN_RULES`` (same experiment, milder gains)."""
    ku = check_range("ku", ku, 0.0, math.inf, "Pa/rad", lo_open=True)
    tu = check_range("tu_s", tu_s, 0.0, math.inf, "s", lo_open=True)
    if rule not in ZN_RULES:
        raise ParameterError(f"rule = {rule!r}; allowed: {', '.join(ZN_RULES)}")
    kp, ti, td = ZN_RULES[rule]
    return ZnGains(kp=kp * ku, ti_s=ti * tu, td_s=td * tu)


class Oscillation(NamedTuple):
    ratio_per_period: float  # amplitude ratio over one period: < 1 decaying, > 1 growing [-]
    period_s: float  # NaN when fewer than two upward crossings [s]


class UltimateGain(NamedTuple):
    ku: float  # ultimate gain [input unit / output unit]
    tu_s: float  # ultimate period [s]


def noise_std_estimate(y: np.ndarray) -> float:
    """Robust std of white noise on ``y`` from its second differences (unit of y).

    r(k) = y(k) - (y(k-1) + y(k+1)) / 2 has variance 1.5 sigma^2 for white noise and is small for
    a signal sampled well above its frequency; the median absolute deviation ignores outliers.
    """
    y = np.asarray(y, dtype=float)
    if y.size < 5:
        return 0.0
    r = y[1:-1] - 0.5 * (y[:-2] + y[2:])
    mad = float(np.median(np.abs(r - np.median(r))))
    return 1.4826 * mad / math.sqrt(1.5)


def analyse_oscillation(
    y: np.ndarray,
    dt: float,
    discard_fraction: float = 0.25,
    noise_floor: float = 1e-9,
    min_cycles: int = 4,
    period_cv_max: float = 0.2,
    noise_sigmas: float = 3.0,
    min_amplitude_fraction: float = 0.02,
) -> Oscillation:
    """Amplitude ratio per period and period [s] of a SUSTAINED-looking oscillation in ``y``.

    After the transient (``discard_fraction``) cycles are counted by a Schmitt trigger on y
    minus the centre of its 5-95 percentile range, with the threshold h = the largest of
    min(``noise_sigmas`` x the noise std (``noise_std_estimate``), a quarter of the 5-95
    range), ``noise_floor`` x the record's range and half of ``min_amplitude_fraction`` x the
    record's range. Noise below h cannot make a crossing; a wiggle below 2 h (a regulator band
    toggling at the sample rate after a large swing) is no oscillation of the loop. The cap on
    the noise term keeps a fast oscillation (a few samples per period inflates the estimate)
    detectable; the period test then rejects noise. A record is an oscillation only with at
    least ``min_cycles`` full cycles (upward crossing to upward crossing) whose periods agree
    (standard deviation <= ``period_cv_max`` x their mean, or one sample); otherwise it counts
    as decaying (ratio 0, period NaN): pure noise, a settled loop, a single swing. The ratio
    per period is exp(slope x period) of a least-squares line through ln(peak-to-peak of each
    cycle). Non-finite samples count as growing (ratio inf).
    """
    dt = check_dt(dt)
    y_all = np.asarray(y, dtype=float).ravel()
    if not np.all(np.isfinite(y_all)):
        return Oscillation(math.inf, math.nan)
    start = int(len(y_all) * discard_fraction)
    y = y_all[start:]
    if y.size < 8:
        return Oscillation(0.0, math.nan)
    scale = float(np.ptp(y_all))
    # a fast oscillation (a few samples per period) inflates the noise estimate: never let the
    # threshold exceed half of the record's robust half-range, and let the period test reject
    # noise instead
    lo5, hi95 = np.percentile(y, [5.0, 95.0])
    h = max(
        min(noise_sigmas * noise_std_estimate(y), 0.25 * float(hi95 - lo5)),
        noise_floor * max(scale, np.finfo(float).tiny),
    )
    h = max(h, 0.5 * min_amplitude_fraction * scale)  # a wiggle is no instability of the loop
    c = y - 0.5 * float(lo5 + hi95)  # centre of the swing (a median fails on a lopsided wave)
    ups: list[int] = []
    state = 0  # -1 below -h, +1 above +h
    for k, v in enumerate(c):
        if v > h and state <= 0:
            if state < 0:
                ups.append(k)
            state = 1
        elif v < -h and state >= 0:
            state = -1
    if len(ups) < min_cycles + 1:
        return Oscillation(0.0, math.nan)
    idx = np.asarray(ups)
    periods = np.diff(idx) * dt
    # sampled crossings jitter by a sample: a few-samples-per-period mode keeps one-sample slack
    if float(np.std(periods)) > max(period_cv_max * float(np.mean(periods)), dt):
        return Oscillation(0.0, math.nan)
    p2p = np.array([np.ptp(y[a:b]) for a, b in itertools.pairwise(ups)])
    t_mid = 0.5 * (idx[1:] + idx[:-1]) * dt
    period = float(np.mean(periods))
    slope = np.polyfit(t_mid, np.log(p2p), 1)[0]  # d ln(amplitude) / dt [1/s]
    return Oscillation(float(math.exp(slope * period)), period)


def find_ultimate_gain(
    run_p_loop: Callable[[float], np.ndarray],
    dt: float,
    gains_to_try: Sequence[float] | None = None,
    k_start: float = 1.0,
    ratio_tol: float = 0.002,
    gain_rtol: float = 1e-3,
    max_runs: int = 80,
    discard_fraction: float = 0.25,
    refine: bool = True,
) -> UltimateGain:
    """Smallest proportional gain giving a sustained oscillation, and its period [s].

    ``run_p_loop(K)`` returns the closed-loop output series (sampled every ``dt`` [s]) for the
    gain K. ``gains_to_try``: ascending gains to scan for the bracket (default: doubling or
    halving from ``k_start``). A run does not decay when its amplitude ratio per period exceeds
    1 - ``ratio_tol``; it is sustained when the ratio is within ``ratio_tol`` of 1.
    ``refine``: bisect the bracket to ``gain_rtol`` (else return the first scanned gain that does
    not decay, which must then be sustained). Raises ``UltimateGainError`` if no bracket is found
    in ``max_runs`` runs.
    """
    dt = check_dt(dt)
    check_range("ratio_tol", ratio_tol, 0.0, 1.0, lo_open=True, hi_open=True)
    check_range("gain_rtol", gain_rtol, 0.0, 1.0, lo_open=True, hi_open=True)
    runs = 0
    cache: dict[float, Oscillation] = {}

    def probe(k: float) -> Oscillation:
        nonlocal runs
        if k not in cache:
            runs += 1
            if runs > max_runs:
                raise UltimateGainError(f"runs = {runs}; allowed: <= max_runs = {max_runs}")
            cache[k] = analyse_oscillation(run_p_loop(k), dt, discard_fraction)
        return cache[k]

    def sustained(o: Oscillation) -> bool:
        return abs(o.ratio_per_period - 1.0) <= ratio_tol

    thr = 1.0 - ratio_tol  # a gain with a larger ratio per period does not decay
    lo = hi = None  # lo: decaying, hi: not decaying
    if gains_to_try is not None:
        gains = [
            check_range("gains_to_try[i]", g, 0.0, math.inf, lo_open=True) for g in gains_to_try
        ]
        if any(b <= a for a, b in itertools.pairwise(gains)) or not gains:
            raise ParameterError(
                f"gains_to_try = {list(gains_to_try)}; allowed: non-empty ascending"
            )
        for k in gains:
            o = probe(k)
            if o.ratio_per_period > thr:
                hi = k
                break
            lo = k
        if hi is None:
            raise UltimateGainError(
                f"no sustained oscillation found: gains_to_try up to {gains[-1]!r} all decay or"
                " show no consistent cycles above the noise; allowed: a loop that oscillates"
                " (ZN refused rather than tuned on noise)"
            )
        if lo is None:
            if sustained(probe(hi)):
                return UltimateGain(hi, probe(hi).period_s)
            raise UltimateGainError(
                f"gains_to_try[0] = {gains[0]!r} already grows; allowed: start below Ku"
            )
    else:
        k = check_range("k_start", k_start, 0.0, math.inf, lo_open=True)
        if probe(k).ratio_per_period > thr:
            hi = k
            while lo is None:
                k *= 0.5
                if probe(k).ratio_per_period > thr:
                    hi = k
                else:
                    lo = k
        else:
            lo = k
            while hi is None:
                k *= 2.0
                if probe(k).ratio_per_period > thr:
                    hi = k
                else:
                    lo = k
    if not refine:
        if not sustained(probe(hi)):
            raise UltimateGainError(
                f"ratio per period at {hi!r} = {probe(hi).ratio_per_period:.4g}; allowed: within"
                f" ratio_tol = {ratio_tol} of 1 (refine the grid or set refine=True)"
            )
        return UltimateGain(hi, probe(hi).period_s)
    # bisection for the smallest gain that does not decay: lo decays, hi does not
    while (hi - lo) > gain_rtol * hi:
        mid = 0.5 * (lo + hi)
        if probe(mid).ratio_per_period > thr:
            hi = mid
        else:
            lo = mid
    ku = 0.5 * (lo + hi)
    o = probe(ku)
    if not math.isfinite(o.period_s):  # the midpoint sits on the border: take the bracket's top
        ku, o = hi, probe(hi)
    if not math.isfinite(o.period_s):
        raise UltimateGainError(f"period at ku = {ku!r} not measurable; allowed: an oscillation")
    return UltimateGain(ku, o.period_s)
