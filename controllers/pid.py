"""The PID-with-deadband baseline (Khan and Li 2024, eq. 17, after Luo et al.).

Sign convention. This controller uses the error e = theta_ref - theta [rad] (the negative of the
paper's e_theta = theta - theta_r), so that sigma > 0 means "brake the return by inflating the
released chamber": a robot returning fast from a positive bend toward 0 has de/dt > 0 and
gives sigma > 0. With that e (eq. 17)::

    sigma(k) = (e(k) - e(k-1)) / Ts + k1 e(k) + k2 Ts sum_{i<=k} e(i)          [rad/s]
    u(k) = 0                        if |sigma(k)| <= epsilon  (deadband)
    u(k) = 0                        if sigma(k) < 0 and brake_only  (Luo et al.'s rule)
    u(k) = clip(gain * sigma(k), lo, hi)                                        [Pa]

with [lo, hi] = [-p_max, p_max] ([0, p_max] without the opposite chamber). e(k) uses the
reference for time k, i.e. the ``theta_ref_next_rad`` passed at the previous step (at the first
step: ``reset``'s ``theta_ref_rad``, else the first reference given).

Anti-windup (``anti_windup=True``): conditional integration. The new sample e(k) Ts is added to
the sum only if doing so does not push the output further into a limit it already exceeds (the
upper limit hi, or the lower limit, which is 0 with ``brake_only``); sigma is then computed
with the sum actually kept. The sum starts at 0 after ``reset``.

API: ``PidController(PidParams(...))``; ``reset(theta0_rad, u0_pa=0.0, theta_ref_rad=None)``
(``u0_pa`` is not used: the controller has no input history); ``step(theta_rad,
theta_ref_next_rad) -> float`` [Pa]; ``signals()``: sigma [rad/s], e [rad], integral [rad s],
u_raw (gain * sigma) [Pa], u_applied [Pa].
Imports the standard library only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.base import (
    DEFAULT_P_MAX_PA,
    DEFAULT_THETA_LIMIT_RAD,
    NotResetError,
    check_angle,
    check_dt,
    check_range,
    check_step_inputs,
    command_limits,
)


@dataclass(frozen=True)
class PidParams:
    """Parameters of the sigma-form PID with deadband (eq. 17)."""

    dt: float  # control period Ts [s]
    k1: float  # proportional weight in sigma [1/s]
    k2: float  # integral weight in sigma [1/s^2]
    gain_pa_per_rad_s: float  # u = gain * sigma [Pa / (rad/s)]
    epsilon_rad_s: float = 0.0  # deadband on |sigma| [rad/s]
    brake_only: bool = True  # Luo et al.: u = 0 when sigma < 0 [-]
    p_max_pa: float = DEFAULT_P_MAX_PA  # supply limit [Pa]
    allow_negative: bool = True  # negative commands (opposite chamber) possible [-]
    anti_windup: bool = True  # conditional integration at the limits [-]
    theta_limit_rad: float = DEFAULT_THETA_LIMIT_RAD  # plausible |theta| [rad]

    def __post_init__(self) -> None:
        check_dt(self.dt)
        check_range("k1", self.k1, 0.0, math.inf, "1/s")
        check_range("k2", self.k2, 0.0, math.inf, "1/s^2")
        check_range("gain_pa_per_rad_s", self.gain_pa_per_rad_s, 0.0, math.inf, "Pa/(rad/s)")
        check_range("epsilon_rad_s", self.epsilon_rad_s, 0.0, math.inf, "rad/s")
        check_range("p_max_pa", self.p_max_pa, 0.0, math.inf, "Pa", lo_open=True)
        check_range("theta_limit_rad", self.theta_limit_rad, 0.0, math.pi, "rad", lo_open=True)


class PidController:
    """sigma-form PID with deadband and the brake-only rule (see the module docstring)."""

    takes_applied_input = False

    def __init__(self, params: PidParams) -> None:
        self.params = params
        self.dt = float(params.dt)
        self._inv_dt = 1.0 / self.dt
        self._k1, self._k2 = float(params.k1), float(params.k2)
        self._gain = float(params.gain_pa_per_rad_s)
        self._eps = float(params.epsilon_rad_s)
        self._brake = bool(params.brake_only)
        self._aw = bool(params.anti_windup)
        self._lo, self._hi = command_limits(float(params.p_max_pa), bool(params.allow_negative))
        # lowest output the law can produce: 0 with the brake-only rule
        self._lo_eff = max(self._lo, 0.0) if self._brake else self._lo
        self._lim = float(params.theta_limit_rad)
        self._ready = False
        self._sig = (0.0, 0.0, 0.0, 0.0, 0.0)

    def reset(
        self, theta0_rad: float, u0_pa: float = 0.0, theta_ref_rad: float | None = None
    ) -> None:
        """Plant at rest at ``theta0_rad`` [rad]; ``theta_ref_rad`` [rad] as in the module doc."""
        th = check_angle("theta0_rad", theta0_rad, self._lim)
        self._theta0 = th
        self._ref_pending = theta_ref_rad is None
        self._ref = (
            0.0 if theta_ref_rad is None else check_angle("theta_ref_rad", theta_ref_rad, self._lim)
        )
        self._e_prev = self._ref - th
        self._int = 0.0
        self._ready = True
        self._sig = (0.0, self._e_prev, 0.0, 0.0, 0.0)

    def step(self, theta_rad: float, theta_ref_next_rad: float) -> float:
        """Command u(k) [Pa] from theta(k) [rad]; ``theta_ref_next_rad`` is theta_ref(k+1) [rad]."""
        if not self._ready:
            raise NotResetError("PidController.step called before reset(); allowed: reset first")
        check_step_inputs(theta_rad, theta_ref_next_rad, self._lim)
        if self._ref_pending:
            self._ref_pending = False
            self._ref = theta_ref_next_rad
            self._e_prev = theta_ref_next_rad - self._theta0
        e = self._ref - theta_rad
        dt, k2, gain = self.dt, self._k2, self._gain
        pd = (e - self._e_prev) * self._inv_dt + self._k1 * e
        integral = self._int + e * dt
        sigma = pd + k2 * integral
        if self._aw:
            u_raw = gain * sigma
            push = gain * k2 * e  # sign of the integration's effect on u
            if (u_raw > self._hi and push > 0.0) or (u_raw < self._lo_eff and push < 0.0):
                integral = self._int
                sigma = pd + k2 * integral
        u_raw = gain * sigma
        if sigma <= self._eps and sigma >= -self._eps:  # deadband (|sigma| <= epsilon)
            u = 0.0
        elif sigma < 0.0 and self._brake:
            u = 0.0
        else:
            u = self._lo if u_raw < self._lo else self._hi if u_raw > self._hi else u_raw
        self._int = integral
        self._e_prev = e
        self._ref = theta_ref_next_rad
        self._sig = (sigma, e, integral, u_raw, u)
        return u

    def signals(self) -> dict[str, float]:
        """sigma [rad/s], e [rad], integral [rad s], u_raw [Pa], u_applied [Pa] of the last step."""
        sigma, e, integral, u_raw, u = self._sig
        return {
            "sigma": float(sigma),
            "e": float(e),
            "integral": float(integral),
            "u_raw": float(u_raw),
            "u_applied": float(u),
        }
