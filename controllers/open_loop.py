"""Open loop: plain exhaust (command 0 Pa) behind the common controller API.

Every run, with or without feedback, goes through the same loop; this controller only checks
its inputs (a NaN or implausible angle still raises ``MeasurementError``) and returns 0.0 Pa.
API: ``OpenLoop(OpenLoopParams(dt=...))``; ``reset(theta0_rad, u0_pa=0.0)``;
``step(theta_rad, theta_ref_next_rad) -> 0.0``; ``signals() -> {"u_applied": 0.0}``.
Imports the standard library only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.base import (
    DEFAULT_THETA_LIMIT_RAD,
    NotResetError,
    check_angle,
    check_dt,
    check_range,
    check_step_inputs,
)


@dataclass(frozen=True)
class OpenLoopParams:
    """Parameters of the open-loop (exhaust) controller."""

    dt: float  # control period [s]
    theta_limit_rad: float = DEFAULT_THETA_LIMIT_RAD  # plausible |theta| [rad]

    def __post_init__(self) -> None:
        check_dt(self.dt)
        check_range("theta_limit_rad", self.theta_limit_rad, 0.0, math.pi, "rad", lo_open=True)


class OpenLoop:
    """Command 0 Pa (every chamber exhausted) whatever the angle."""

    takes_applied_input = False

    def __init__(self, params: OpenLoopParams) -> None:
        self.params = params
        self.dt = float(params.dt)
        self._lim = float(params.theta_limit_rad)
        self._ready = False

    def reset(self, theta0_rad: float, u0_pa: float = 0.0) -> None:
        """Start at rest at ``theta0_rad`` [rad]; ``u0_pa`` [Pa] is ignored."""
        check_angle("theta0_rad", theta0_rad, self._lim)
        self._ready = True

    def step(self, theta_rad: float, theta_ref_next_rad: float) -> float:
        """Return 0.0 Pa after checking theta(k) and theta_ref(k+1) [rad]."""
        if not self._ready:
            raise NotResetError("OpenLoop.step called before reset(); allowed: reset first")
        check_step_inputs(theta_rad, theta_ref_next_rad, self._lim)
        return 0.0

    def signals(self) -> dict[str, float]:
        """{"u_applied": 0.0} [Pa]."""
        return {"u_applied": 0.0}
