"""The common controller API, its errors and the input checks every controller shares.

Every controller in this package (``OpenLoop``, ``SmcController``, ``PidController``) offers:

* construction from typed frozen parameter dataclasses (units beside each field);
* ``dt`` [s]: the control period the controller was designed for;
* ``reset(theta0_rad, u0_pa=0.0)``: the plant is at rest at ``theta0_rad`` [rad] under the input
  ``u0_pa`` [Pa]; all histories are filled with these values;
* ``step(theta_rad, theta_ref_next_rad) -> float``: given the measured angle theta(k) [rad] and
  the reference for the next sample theta_ref(k+1) [rad], return the signed pressure command
  u(k) [Pa] to hold during the next period (u >= 0: the released chamber; u < 0: the opposite
  chamber, see ``controllers.chamber_map``). The command is already clipped to the actuator range;
* ``signals() -> dict[str, float]``: internals of the last step (SI units) for logging;
* ``takes_applied_input`` (declared, a class attribute): True when ``step`` also takes
  ``u_applied_prev`` [Pa], the input the plant really applied (the SMC); such a controller also
  declares ``input_delay`` [periods] from a command to the model input it sets.

A measured angle or a reference that is NaN, infinite or outside the plausible range
(``|theta| <= theta_limit_rad``, default 90 deg) raises ``MeasurementError`` instead of
producing a command. All errors are ``ValueError`` subclasses whose one-line message names the
parameter, its value and the allowed range.

Imports: the standard library only (the package never imports mujoco, serial, rerun, scipy or
``twin``).
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

RAD2DEG = 180.0 / math.pi
DEFAULT_THETA_LIMIT_RAD = math.pi / 2.0  # 90 deg
DEFAULT_P_MAX_PA = 60e3  # 60 kPa

# Model units understood by the controllers: factor from SI to the unit (x_unit = factor * x_SI).
Y_UNITS: dict[str, float] = {"rad": 1.0, "deg": RAD2DEG}
U_UNITS: dict[str, float] = {"Pa": 1.0, "kPa": 1e-3}


class ControllerError(ValueError):
    """Base class of every error raised by the controllers package."""


class ParameterError(ControllerError):
    """A controller parameter outside its allowed range."""


class ModelError(ControllerError):
    """A plant model the controller cannot be built from."""


class MeasurementError(ControllerError):
    """A measurement or reference fed to ``step`` that is not finite or not plausible."""


class NotResetError(ControllerError):
    """``step`` called before ``reset``."""


@runtime_checkable
class Controller(Protocol):
    """What every controller offers (see the module docstring)."""

    dt: float  # control period [s]
    takes_applied_input: bool  # step(..., u_applied_prev=...) is accepted

    def reset(self, theta0_rad: float, u0_pa: float = 0.0) -> None: ...

    def step(self, theta_rad: float, theta_ref_next_rad: float) -> float: ...

    def signals(self) -> dict[str, float]: ...


# ---- parameter checks (construction time, not the hot path) ---------------------------------
def check_finite(name: str, value: float, unit: str = "") -> float:
    """Return ``float(value)`` or raise ParameterError if it is not a finite number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(
            f"{name} = {value!r}; allowed: a finite number {unit}".rstrip()
        ) from None
    if not math.isfinite(v):
        u = f" {unit}" if unit else ""
        raise ParameterError(f"{name} = {v!r}{u}; allowed: finite")
    return v


def check_range(
    name: str,
    value: float,
    lo: float = -math.inf,
    hi: float = math.inf,
    unit: str = "",
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """Return ``float(value)`` if finite and inside [lo, hi] (open ends as flagged), else raise."""
    v = check_finite(name, value, unit)
    bad_lo = v <= lo if lo_open else v < lo
    bad_hi = v >= hi if hi_open else v > hi
    if bad_lo or bad_hi:
        left = "(" if lo_open or lo == -math.inf else "["
        right = ")" if hi_open or hi == math.inf else "]"
        u = f" {unit}" if unit else ""
        raise ParameterError(f"{name} = {v!r}{u}; allowed: {left}{lo!r}, {hi!r}{right}{u}")
    return v


def check_dt(dt: float, name: str = "dt") -> float:
    """A sample time [s]: finite and > 0."""
    return check_range(name, dt, 0.0, math.inf, "s", lo_open=True)


def check_same_dt(name_a: str, dt_a: float, name_b: str, dt_b: float, rtol: float = 1e-9) -> None:
    """Raise ParameterError unless two sample times agree to ``rtol``."""
    if abs(dt_a - dt_b) > rtol * max(abs(dt_a), abs(dt_b)):
        raise ParameterError(
            f"{name_a} = {dt_a!r} s differs from {name_b} = {dt_b!r} s; allowed: equal"
            f" to rtol {rtol:g}"
        )


# ---- run-time checks (cheap test inline, message built only on failure) ---------------------
def bad_angle(name: str, value: float, limit_rad: float) -> MeasurementError:
    """The error for an angle that is not finite or outside [-limit, limit] [rad]."""
    return MeasurementError(
        f"{name} = {value!r} rad; allowed: finite, |{name}| <= {limit_rad:.6g} rad"
        f" ({limit_rad * RAD2DEG:.6g} deg)"
    )


def bad_pressure(name: str, value: float) -> MeasurementError:
    """The error for a pressure that is not finite."""
    return MeasurementError(f"{name} = {value!r} Pa; allowed: finite")


def check_angle(name: str, value: float, limit_rad: float) -> float:
    """Return ``float(value)`` if finite with |value| <= limit_rad, else raise MeasurementError."""
    v = float(value)
    if not -limit_rad <= v <= limit_rad:  # also False for NaN
        raise bad_angle(name, v, limit_rad)
    return v


def check_step_inputs(theta_rad: float, theta_ref_next_rad: float, limit_rad: float) -> None:
    """The checks every ``step`` makes: both angles finite and within +-``limit_rad``."""
    if not -limit_rad <= theta_rad <= limit_rad:  # also False for NaN
        raise bad_angle("theta_rad", theta_rad, limit_rad)
    if not -limit_rad <= theta_ref_next_rad <= limit_rad:
        raise bad_angle("theta_ref_next_rad", theta_ref_next_rad, limit_rad)


def clip(x: float, lo: float, hi: float) -> float:
    """``x`` limited to [lo, hi] (plain floats, no numpy)."""
    return lo if x < lo else hi if x > hi else x


def command_limits(p_max_pa: float, allow_negative: bool) -> tuple[float, float]:
    """Signed command range [Pa]: [-p_max, p_max], or [0, p_max] without the opposite chamber."""
    return (-p_max_pa if allow_negative else 0.0), p_max_pa
