"""The reset's rest: settle until the body is at rest, or refuse in one line with why."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from twin.physics.body import buckling_factor
from twin.physics.config import TwinConfig
from twin.physics.sensor import tilt_from_quat
from twin.plant import N_CHAMBERS, InitialState, PlantError

REST_QACC = 1e-2  # max |qacc| [rad/s^2, m/s^2] with qvel = 0: at rest (moves < 0.01 deg more)


def settle_until_rest(
    cfg: TwinConfig,
    m: mujoco.MjModel,
    d: mujoco.MjData,
    act_ids: np.ndarray,
    quat_adr: int,
    critical_damping: np.ndarray,
    chunk_s: float,
    max_s: float = 30.0,
) -> None:
    """Go on settling ``d`` (already settled ``chunk_s``) until the body is at rest, else refuse.

    ``critical_damping``: the per-dof damping critical for the first mode without gravity.
    Gravity softens a body near buckling (first mode omega1 sqrt(1 - 1/margin)): that damping
    then overdamps it and it creeps for minutes, so the settling goes on with the damping
    critical for the softened mode. A rest bent past 90 deg from the upright is refused too
    (the controllers and the angle measurement end there).
    """
    margin = buckling_factor(cfg.body) if cfg.sim.gravity else math.inf
    soft = math.sqrt(max(1.0 - 1.0 / margin, 1e-4))
    m.dof_damping[:] = critical_damping / soft
    spent = chunk_s
    while True:
        qvel = d.qvel.copy()
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        residual = float(np.abs(d.qacc).max())
        d.qvel[:] = qvel
        if residual < REST_QACC or spent >= max_s or not math.isfinite(residual):
            break
        mujoco.mj_step(m, d, nstep=max(1, round(chunk_s / m.opt.timestep)))
        spent += chunk_s
    angle = tilt_from_quat(d.sensordata[quat_adr : quat_adr + 4])[0]  # this pose (mj_forward)
    held = float(np.max(d.ctrl[act_ids])) / 1e3
    if not residual < REST_QACC:
        raise PlantError(
            f"the reset held at {held:g} kPa did not come to rest in {spent:g} s (max |qacc|"
            f" {residual:.3g}, buckling margin {margin:.3g}); allowed: a body that settles (a"
            " margin well above 1: stiffer, shorter or lighter)"
        )
    if abs(angle) >= math.pi / 2:
        raise PlantError(
            f"held at {held:g} kPa the body rests bent {math.degrees(abs(angle)):.0f} deg"
            f" (buckling margin {margin:.3g}); allowed: below 90 deg (a lower"
            " experiment.actuation_pressure_pa or a stiffer body)"
        )


def held_pressures(initial: InitialState, supply_pa: float) -> list[float]:
    """``initial.held_pressure_pa`` as floats [Pa gauge]; ValueError (one line) for a wrong
    count or a pressure outside 0 .. ``supply_pa``."""
    held = [float(p) for p in initial.held_pressure_pa]
    if len(held) != N_CHAMBERS:
        raise ValueError(f"held_pressure_pa has {len(held)} values; allowed: {N_CHAMBERS}")
    for i, p in enumerate(held):
        if not (math.isfinite(p) and 0.0 <= p <= supply_pa):
            raise ValueError(
                f"held pressure of chamber {i} = {p / 1e3:g} kPa; allowed: 0 to the supply"
                f" pressure {supply_pa / 1e3:g} kPa"
            )
    return held
