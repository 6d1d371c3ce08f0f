"""Ziegler-Nichols tuning of the PID baseline by experiment on the twin (Khan and Li 2024, 5.3).

The ultimate gain Ku [Pa/rad] and period Tu [s] come from a proportional loop on the deactuation
plant: the chamber is held at the actuation pressure, released, and from then on the signed
command u = -K theta [Pa] (clipped to the supply, negative values inflating the opposite chamber)
drives the same pressure setpoints as every controller. ``find_ultimate_gain`` brackets and
bisects the smallest K whose oscillation no longer decays (a run of pure sensor noise is no
oscillation: ``UltimateGainError`` when none is found); the ZN "some overshoot" rule then gives
the PID (``controllers.ziegler_nichols.zn_gains``). Nothing is cached here: one search is a few
dozen 3 s runs, so callers keep the result (``twin.experiments.design.ControllerDesign`` does).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.ziegler_nichols import UltimateGain, ZnGains, find_ultimate_gain, zn_gains
from twin.experiments.episode import DeactuationSpec, run_deactuation
from twin.physics.config import TwinConfig

# The sigma-form PID brakes only once de/dt exceeds |e| / Td: the classic Td = Tu / 8 brakes too
# late to beat open loop on the twin (residual 13 deg vs 17 on the bluetooth twin), the ZN
# "some overshoot" rule (Kp = 0.33 Ku, Ti = Tu / 2, Td = Tu / 3) from the same experiment does
# (5.1 deg; docs/control.md).
ZN_RULE = "some-overshoot"
P_LOOP_DURATION_S = 3.0  # long enough for about ten periods of the body's swing [s]
GAINS_TO_TRY_PA_PER_RAD = tuple(1e3 * 2.0**k for k in range(0, 12))  # 1 kPa/rad .. 2 MPa/rad


class _PLoop:
    """u = -K theta [Pa], clipped to +- p_max (the ultimate-gain experiment's controller)."""

    takes_applied_input = False

    def __init__(self, gain_pa_per_rad: float, dt: float, p_max_pa: float) -> None:
        self.gain, self.dt, self.p_max = float(gain_pa_per_rad), float(dt), float(p_max_pa)

    def reset(
        self, theta0_rad: float, u0_pa: float = 0.0, theta_ref_rad: float | None = None
    ) -> None:
        pass

    def step(self, theta_rad: float, theta_ref_next_rad: float) -> float:
        if not math.isfinite(theta_rad):
            raise ValueError(f"theta_rad = {theta_rad!r}; allowed: finite")
        return min(max(-self.gain * (theta_rad - theta_ref_next_rad), -self.p_max), self.p_max)

    def signals(self) -> dict[str, float]:
        return {}


def p_loop_response(
    cfg: TwinConfig, gain_pa_per_rad: float, duration_s: float = P_LOOP_DURATION_S
) -> np.ndarray:
    """Signed angle [rad] after release under u = -K theta on a fresh twin of ``cfg``."""
    from twin.physics.twin_plant import TwinPlant

    e = cfg.experiment
    spec = DeactuationSpec(e.chamber, e.actuation_pressure_pa, e.settle_s, 0.0, duration_s)
    plant = TwinPlant(cfg)
    try:
        run = run_deactuation(
            plant,
            _PLoop(gain_pa_per_rad, cfg.sim.control_period_s, cfg.pneumatics.supply_pressure_pa),
            spec,
        )
    finally:
        plant.close()
    return run.signed_angle_rad[run.release_index :]


def tune_on_twin(
    cfg: TwinConfig, duration_s: float = P_LOOP_DURATION_S
) -> tuple[UltimateGain, ZnGains]:
    """Ku [Pa/rad] and Tu [s] of the P-loop on the twin, and the ZN PID gains (``ZN_RULE``)."""
    ult = find_ultimate_gain(
        lambda k: p_loop_response(cfg, k, duration_s),
        cfg.sim.control_period_s,
        gains_to_try=GAINS_TO_TRY_PA_PER_RAD,
        gain_rtol=0.02,
        ratio_tol=0.02,
        max_runs=40,
    )
    return ult, zn_gains(ult.ku, ult.tu_s, ZN_RULE)


def ultimate_gain_on_twin(cfg: TwinConfig, duration_s: float = P_LOOP_DURATION_S) -> UltimateGain:
    """Ku [Pa/rad] and Tu [s] of the P-loop on the twin (one search; see ``tune_on_twin``)."""
    return tune_on_twin(cfg, duration_s)[0]
