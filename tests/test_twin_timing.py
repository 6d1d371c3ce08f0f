"""The timing of the twin's physics step: what a sample holds, when the force acts, and the
order at which the within-period response converges in the physics step h.

References independent of the code under test: MuJoCo's own mj_forward on a copy of the state
(what the sample and the chamber volumes must be), plain mj_step with the same inputs (the
trajectory the extra stage evaluations must not change), and Richardson's ratio of successive
differences at h, h/2, h/4 (about 2 for a first-order scheme, 4 for a second-order one).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from twin.physics import gas_native
from twin.physics.config import TwinConfig
from twin.physics.sensor import tilt_from_quat
from twin.physics.twin_plant import TwinPlant
from twin.plant import Command, InitialState

NATIVE = [False] + ([True] if gas_native.load() is not None else [])


def _first_sample(dt: float, kind: str) -> tuple[float, float]:
    """(signed angle [deg], chamber 0 gauge pressure [Pa]) one control period after a 20 kPa
    setpoint step from rest (``step``) or a release from 33 kPa (``release``)."""
    plant = TwinPlant(TwinConfig().with_overrides({"sim.physics_dt_s": dt}))
    if kind == "step":
        plant.reset(InitialState(settle_s=0.5))
        m = plant.step(Command.pressures([20e3, 0, 0, 0, 0, 0]))
    else:
        plant.reset(InitialState.chamber_held(0, 33e3, settle_s=1.5))
        m = plant.step(Command.pressures([0.0] * 6))
    return math.degrees(m.signed_angle_rad(0)), float(m.pressure_pa[0])


@pytest.mark.parametrize("kind", ["step", "release"])
def test_the_within_period_response_converges_at_second_order(kind):
    y = np.array([_first_sample(dt, kind) for dt in (1e-3, 5e-4, 2.5e-4)])
    d1, d2 = y[0] - y[1], y[1] - y[2]
    # angle: successive differences shrink by >= 3 per halving (first order gives 2; the twin
    # before the fix: 0.08 -> 0.05 deg for the step, 0.125 -> 0.075 deg for the release)
    assert abs(d2[0]) * 3.0 <= abs(d1[0]), (kind, d1[0], d2[0])
    # and the 1 ms answer is within 0.01 deg of the 0.25 ms one (it was 0.13 / 0.2 deg off)
    assert abs(y[0, 0] - y[2, 0]) <= 0.01, (kind, y[:, 0])
    if kind == "release":  # the pressure falling through the exhaust converges likewise
        assert abs(d2[1]) * 3.0 <= abs(d1[1]), (d1[1], d2[1])


@pytest.mark.parametrize("native", NATIVE)
def test_the_sample_is_the_state_at_the_end_of_the_period(native):
    plant = TwinPlant(native=native)
    plant.reset(InitialState(settle_s=0.3))
    for _ in range(3):  # the body moving fast: a stale sample would differ by ~0.1 deg
        m = plant.step(Command.pressures([25e3, 0, 0, 0, 0, 0]))
    d, model = plant.data, plant.model
    ref = mujoco.MjData(model)
    ref.qpos[:], ref.qvel[:], ref.time = d.qpos, d.qvel, d.time
    mujoco.mj_forward(model, ref)
    q = model.sensor("imu_quat").adr[0]
    g = model.sensor("imu_gyro").adr[0]
    angle, direction = tilt_from_quat(ref.sensordata[q : q + 4])
    assert m.angle_rad == pytest.approx(angle, rel=1e-12, abs=1e-15)
    assert m.direction_rad == pytest.approx(direction, rel=1e-12, abs=1e-15)
    np.testing.assert_allclose(m.extras["gyro_rad_s"], ref.sensordata[g : g + 3], rtol=1e-12)
    assert np.abs(ref.sensordata[g : g + 3]).max() > 0.5  # rad/s: it really moves
    # the chamber volumes (and so the pressures) are those of the end state's tendon lengths
    pn = plant.pneumatics
    vols = pn.volumes_from_lengths(ref.ten_length[plant._ten_ids])
    np.testing.assert_allclose(pn.volume, vols, rtol=1e-14, atol=0)
    gauge = [pn.gas.pressure(pn.mass[i], vols[i]) - pn.p_atm for i in range(6)]
    np.testing.assert_allclose(m.pressure_pa, gauge, rtol=1e-12, atol=1e-9)


def test_a_sample_one_period_old_is_the_previous_periods_end_state():
    lagged = TwinPlant(TwinConfig().with_overrides({"sensor.latency_s": 0.02}))
    fresh = TwinPlant()
    runs = []
    for plant in (lagged, fresh):
        plant.reset(InitialState(settle_s=0.3))
        cmds = [Command.pressures([30e3 * (k < 4), 0, 0, 0, 0, 0]) for k in range(8)]
        runs.append([plant.step(c).angle_rad for c in cmds])
    lag, now = np.asarray(runs[0]), np.asarray(runs[1])
    np.testing.assert_allclose(lag[1:], now[:-1], rtol=1e-12, atol=0)
    assert np.ptp(now) > math.radians(5)


def test_the_stage_evaluations_leave_the_trajectory_of_plain_mj_step_bit_for_bit():
    plant = TwinPlant(native=False)  # the Python loop, whose controls can be recorded
    plant.reset(InitialState(settle_s=0.3))
    pn, d = plant.pneumatics, plant.data
    start = (d.qpos.copy(), d.qvel.copy())
    inputs = []
    gas_step = pn.gas_step

    def recording_gas_step():
        ctrl = gas_step()
        inputs.append((list(ctrl), (-plant._damp_explicit * d.qvel).copy()))
        return ctrl

    pn.gas_step = recording_gas_step
    for k in range(5):
        plant.step(Command.pressures([25e3 * (k < 3), 0, 0, 10e3, 0, 0]))
    m = plant.model
    ref = mujoco.MjData(m)
    ref.qpos[:], ref.qvel[:] = start
    for ctrl, qfrc in inputs:
        ref.ctrl[plant._act_ids] = ctrl
        ref.qfrc_applied[:] = qfrc
        mujoco.mj_step(m, ref)
    np.testing.assert_array_equal(ref.qpos, d.qpos)
    np.testing.assert_array_equal(ref.qvel, d.qvel)
    assert len(inputs) == 5 * plant.cfg.steps_per_control


def test_trapezoidal_damping_halves_the_model_damping_and_applies_the_rest_explicitly():
    plant = TwinPlant()
    beta = plant.cfg.body.damping_beta_s
    k = plant.model.jnt_stiffness[plant.model.dof_jntid]
    # the physical damping beta * k (the MJCF carries 12 digits), half of it in the model
    # (implicit), half applied explicitly
    total = plant.model.dof_damping + plant._damp_explicit
    np.testing.assert_allclose(total, beta * k, rtol=1e-9)
    np.testing.assert_allclose(plant._damp_explicit, plant.model.dof_damping, rtol=1e-15)
    rk4 = TwinPlant(
        TwinConfig().with_overrides({"sim.integrator": "RK4", "sim.physics_dt_s": 0.0002})
    )
    np.testing.assert_allclose(rk4.model.dof_damping, beta * k, rtol=1e-9)
    assert not rk4._damp_explicit.any()
