"""The target impedance of the sliding-mode controller (Khan and Li 2024, eqs. 6, 7, 16).

Continuous model of the error e = theta - theta_ref [rad] (eq. 16, where the vibration-damping
force f = c e of eq. 6 is folded into the stiffness, k_bar = k - c k_f, so the K_f f term
vanishes)::

    m e'' + b e' + k_bar e = 0

Backward-Euler discretisation with sample time T (eq. 7)::

    c1 e(k-1) + c2 e(k) + c3 e(k+1) = 0
    c1 = M = m / T^2,  c2 = B = -2 m / T^2 - b / T,  c3 = K = m / T^2 + b / T + k_bar

Only the ratios m : b : k_bar shape the response; the coefficients c1..c3 are in
[1/s^2] if m = 1 (m, b, k_bar are then in [-], [1/s], [1/s^2]).
Imports numpy and the standard library only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.base import ParameterError, check_dt, check_range, check_same_dt


@dataclass(frozen=True)
class ImpedanceSpec:
    """Continuous target impedance m e'' + b e' + k_bar e = 0 (eq. 16)."""

    m: float  # inertia [-] (scale; 1 in the paper)
    b: float  # damping [1/s when m = 1]
    k_bar: float  # stiffness including the damping force f = c e: k - c k_f [1/s^2 when m = 1]

    def __post_init__(self) -> None:
        check_range("m", self.m, 0.0, math.inf, lo_open=True)
        check_range("b", self.b, 0.0, math.inf)
        check_range("k_bar", self.k_bar, 0.0, math.inf)

    @classmethod
    def from_force_gain(cls, m: float, b: float, k: float, c: float, k_f: float) -> ImpedanceSpec:
        """Eq. 16 from eq. 6 with f = c e: k_bar = k - c k_f."""
        return cls(m=m, b=b, k_bar=k - c * k_f)

    def natural_frequency_rad_s(self) -> float:
        """Undamped natural frequency sqrt(k_bar / m) [rad/s]."""
        return math.sqrt(self.k_bar / self.m)

    def damping_ratio(self) -> float:
        """b / (2 sqrt(m k_bar)) [-]; inf when k_bar = 0."""
        den = 2.0 * math.sqrt(self.m * self.k_bar)
        return self.b / den if den > 0 else math.inf

    def discretize(self, dt: float) -> DiscreteImpedance:
        """Eq. 7 with sample time ``dt`` [s]."""
        T = check_dt(dt)
        c1 = self.m / T**2
        c2 = -2.0 * self.m / T**2 - self.b / T
        c3 = self.m / T**2 + self.b / T + self.k_bar
        return DiscreteImpedance(c1=c1, c2=c2, c3=c3, dt=T)


@dataclass(frozen=True)
class DiscreteImpedance:
    """c1 e(k-1) + c2 e(k) + c3 e(k+1) = 0 with sample time ``dt`` (eq. 7)."""

    c1: float  # M = m / T^2 [same unit as c3]
    c2: float  # B = -2 m / T^2 - b / T
    c3: float  # K = m / T^2 + b / T + k_bar, must be > 0
    dt: float  # sample time [s]

    def __post_init__(self) -> None:
        check_range("c1", self.c1)
        check_range("c2", self.c2)
        check_range("c3", self.c3, 0.0, math.inf, lo_open=True)
        check_dt(self.dt)

    def poles(self) -> np.ndarray:
        """Roots of c3 z^2 + c2 z + c1 (complex (2,))."""
        return np.roots([self.c3, self.c2, self.c1])

    def is_stable(self) -> bool:
        return bool(np.all(np.abs(self.poles()) < 1.0))

    def residual(self, e_prev: float, e: float, e_next: float) -> float:
        """c1 e(k-1) + c2 e(k) + c3 e(k+1): the sliding function of eq. 8 (f folded in)."""
        return self.c1 * e_prev + self.c2 * e + self.c3 * e_next

    def free_response(self, e0: float, n_steps: int) -> np.ndarray:
        """e(0..n_steps) (n_steps + 1,) of eq. 7 released at rest: e(-1) = e(0) = e0.

        Units of ``e0`` are kept (rad for an angle error).
        """
        if int(n_steps) != n_steps or n_steps < 0:
            raise ParameterError(f"n_steps = {n_steps!r}; allowed: integer >= 0")
        e0 = check_range("e0", e0)
        a1 = -self.c2 / self.c3
        a2 = -self.c1 / self.c3
        out = [e0]
        e_prev, e = e0, e0
        for _ in range(int(n_steps)):
            e_prev, e = e, a1 * e + a2 * e_prev
            out.append(e)
        return np.asarray(out)

    def theta_free_response(
        self, theta0_rad: float, n_steps: int, theta_ref_rad: float = 0.0
    ) -> np.ndarray:
        """theta(0..n_steps) [rad] of the target impedance released at rest from ``theta0_rad``
        toward the constant reference ``theta_ref_rad``; times are k * dt [s]."""
        ref = check_range("theta_ref_rad", theta_ref_rad, unit="rad")
        return ref + self.free_response(theta0_rad - ref, n_steps)


def discrete_on(impedance: ImpedanceSpec | DiscreteImpedance, dt: float) -> DiscreteImpedance:
    """``impedance`` on the control period ``dt`` [s]: a spec is discretised there, a discrete
    one must already carry that ``dt`` (refused in one line otherwise, never resampled)."""
    if isinstance(impedance, ImpedanceSpec):
        return impedance.discretize(dt)
    if isinstance(impedance, DiscreteImpedance):
        check_same_dt("impedance.dt", impedance.dt, "model.dt", float(dt))
        return impedance
    raise ParameterError(
        f"impedance = {type(impedance).__name__}; allowed: ImpedanceSpec or DiscreteImpedance"
    )
