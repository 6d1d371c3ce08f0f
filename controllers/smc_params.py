"""Parameters of the sliding-mode controller and the defaults of its variants (units beside
each field). ``variant="paper"``: eqs. 3, 11-13, 15 exactly; ``variant="robust"`` (default): see
``controllers.smc`` for the derivation and docs/control.md for what each setting gave.
Imports the standard library only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.base import DEFAULT_P_MAX_PA, DEFAULT_THETA_LIMIT_RAD, ParameterError, check_range

# Defaults of each variant for the fields left at None (see the module docstring).
VARIANTS: dict[str, dict[str, float | bool]] = {
    "paper": {
        "gain_ratio": 0.8,
        "dhat_filter_s": 0.0,
        "dhat_nyquist_zero": False,
        "switching_average": False,
        "gain_decay": 1.0,
        "reference_model": False,
        "tracking_pole": 0.5,
        "command_deadband_pa": 0.0,
        "sensor_noise_std_rad": 0.0,
    },
    "robust": {
        "gain_ratio": 0.3,
        "dhat_filter_s": 0.025,
        "dhat_nyquist_zero": True,
        "switching_average": False,
        "gain_decay": 0.7,
        "reference_model": True,
        "tracking_pole": 0.7,
        "command_deadband_pa": 2000.0,
        "sensor_noise_std_rad": 0.0,
    },
}


@dataclass(frozen=True)
class SmcParams:
    """Tuning-free parameters of the SMC (G and delta follow from the model, see module doc)."""

    p_max_pa: float = DEFAULT_P_MAX_PA  # supply limit; command clipped to [-p_max, p_max] [Pa]
    allow_negative: bool = True  # negative commands (opposite chamber) possible [-]
    variant: str = "robust"  # "robust" (default design) or "paper" (eqs. 3, 11-13, 15 exactly)
    gain_ratio: float | None = None  # a = G / delta, in [0, 1) [-]; None: the variant's
    disturbance_step_bound_rad: float | None = None  # D >= |d(k)-d(k-1)| [rad]; None: 2 r
    switching_gain: float | None = None  # explicit G [units of s, SI] (experiments only)
    boundary_width: float | None = None  # explicit delta [units of s, SI] (experiments only)
    theta_limit_rad: float = DEFAULT_THETA_LIMIT_RAD  # plausible |theta|, |theta_ref| [rad]
    require_minimum_phase: bool = True  # refuse B(z) zeros with |z| >= 1 [-]
    input_delay: int | None = None  # periods from a command to the model input it sets [-];
    # None: model.meta["command_to_input_delay"] if given, else 0 (the paper's assumption)
    dhat_filter_s: float | None = None  # time constant of the d_hat low-pass [s]; 0: none
    dhat_nyquist_zero: bool | None = None  # average d_hat over two samples (zero at z = -1)
    switching_average: bool | None = None  # u_sw from (s(k-1) + s(k-2)) / 2 instead of s(k-1)
    gain_decay: float | None = None  # G is multiplied by this at each sign change of s [-]
    reference_model: bool | None = None  # track the eq. 7 free response from the release
    tracking_pole: float | None = None  # double pole of the deviation from it [-], in [0, 1)
    command_deadband_pa: float | None = None  # |u| below this gives u = 0 (valves rest) [Pa]
    sensor_noise_std_rad: float | None = None  # noise the boundary layer must contain [rad]

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ParameterError(f"variant = {self.variant!r}; allowed: {', '.join(VARIANTS)}")
        defaults = VARIANTS[self.variant]
        for name, value in defaults.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        check_range("p_max_pa", self.p_max_pa, 0.0, math.inf, "Pa", lo_open=True)
        check_range("gain_ratio", self.gain_ratio, 0.0, 1.0, hi_open=True)
        check_range("dhat_filter_s", self.dhat_filter_s, 0.0, 10.0, "s")
        check_range("tracking_pole", self.tracking_pole, 0.0, 1.0, hi_open=True)
        check_range("gain_decay", self.gain_decay, 0.0, 1.0)
        check_range("command_deadband_pa", self.command_deadband_pa, 0.0, math.inf, "Pa")
        check_range("sensor_noise_std_rad", self.sensor_noise_std_rad, 0.0, 0.5, "rad")
        if self.disturbance_step_bound_rad is not None:
            check_range(
                "disturbance_step_bound_rad", self.disturbance_step_bound_rad, 0.0, math.inf, "rad"
            )
        # explicit gains: both positive and G < delta (the reaching law contracts inside the
        # layer); delta = 0 alone would quietly switch the boundary layer off
        if self.switching_gain is not None:
            check_range("switching_gain", self.switching_gain, 0.0, math.inf, lo_open=True)
        if self.boundary_width is not None:
            check_range("boundary_width", self.boundary_width, 0.0, math.inf, lo_open=True)
        if self.switching_gain is not None and self.boundary_width is not None:
            if not self.switching_gain < self.boundary_width:
                raise ParameterError(
                    f"switching_gain = {self.switching_gain!r}; allowed: < boundary_width ="
                    f" {self.boundary_width!r} (G < delta)"
                )
        check_range("theta_limit_rad", self.theta_limit_rad, 0.0, math.pi, "rad", lo_open=True)
        if self.input_delay is not None and (
            int(self.input_delay) != self.input_delay or not 0 <= self.input_delay <= 5
        ):
            raise ParameterError(
                f"input_delay = {self.input_delay!r} periods; allowed: an integer 0..5"
            )
