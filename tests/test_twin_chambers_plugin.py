"""The chambers as a MuJoCo engine plugin against today's codes: the ctypes period loop and the
pure-Python reference (the same algorithm), and the plugin model stepped by MuJoCo alone
(mj_step, mujoco.rollout, mujoco.batch) against the twin's own loop."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from twin.physics import chambers, gas_native
from twin.physics.config import TwinConfig
from twin.physics.twin_plant import TwinPlant
from twin.plant import Command, InitialState

pytestmark = pytest.mark.skipif(gas_native.load() is None, reason="no C compiler")


def _commands(n: int = 100) -> list[Command]:
    rng = np.random.default_rng(5)
    out = []
    for k in range(n):
        if k % 25 < 12:  # setpoints every period on two opposite chambers
            a, b = rng.uniform(0.0, 40e3, size=2)
            out.append(Command.pressures([a, 0.0, 0.0, b, 0.0, 0.0]))
        else:
            out.append(Command.valves(rng.choice([1, 2, 3], size=6)))
    return out


def _run(cfg: TwinConfig, **kw) -> tuple[np.ndarray, TwinPlant]:
    plant = TwinPlant(cfg, **kw)
    plant.reset(InitialState.chamber_held(0, 35e3, settle_s=0.5))
    rows = []
    for cmd in _commands():
        m = plant.step(cmd)
        extras = [*m.extras["gyro_rad_s"], *m.extras["accel_m_s2"], m.sample_age_s, m.fresh]
        rows.append([m.angle_rad, m.direction_rad, *m.pressure_pa, *m.valve_state, *extras])
    return np.asarray(rows), plant


@pytest.mark.parametrize(
    "overrides",
    [
        {},
        {"sim.physics_dt_s": 5e-4},
        {"pneumatics.wall_compliance_m3_pa": 3e-11},
        {"sensor.latency_s": 0.015},
        {"sensor.latency_s": 0.015, "sensor.noise_std_rad": 1e-3, "sensor.drop_probability": 0.1},
    ],
)
def test_the_plugin_gives_the_numbers_of_the_ctypes_loop_and_of_python(overrides):
    cfg = TwinConfig().with_overrides(overrides)
    plug, p1 = _run(cfg, plugin=True)
    loop, p2 = _run(cfg, plugin=False)
    py, p3 = _run(cfg, native=False)
    assert p1.plugin and not p2.plugin and p2.native and not p3.native
    np.testing.assert_array_equal(plug[:, 8:14], loop[:, 8:14])  # valve states
    np.testing.assert_allclose(plug, loop, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(plug[:, :8], py[:, :8], rtol=1e-12, atol=1e-9)
    assert np.ptp(plug[:, 2]) > 20e3 and np.ptp(plug[:, 5]) > 20e3  # both chambers moved
    np.testing.assert_allclose(p1.data.qpos, p2.data.qpos, rtol=0, atol=1e-12)


def _armed() -> tuple[TwinPlant, np.ndarray]:
    plant = TwinPlant(TwinConfig().with_overrides({"sensor.latency_s": 0.004}))
    plant.reset(InitialState.chamber_held(0, 30e3, settle_s=0.3))
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(plant.model, spec))
    mujoco.mj_getState(plant.model, plant.data, state, spec)
    return plant, state


def _setpoints(n: int) -> np.ndarray:
    k = np.arange(n)[:, None]
    sp = np.zeros((n, 6))
    sp[:, [0]] = 15e3 + 10e3 * np.sin(k / 3.0)
    sp[:, [3]] = 12e3 * (k % 7 < 3)
    return sp


def test_mj_step_alone_steps_the_whole_twin():
    plant, state = _armed()
    sp = _setpoints(30)
    ref = [plant.step(Command.pressures(s)) for s in sp]
    m = plant.model
    d = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    mujoco.mj_setState(m, d, state, spec)
    adr = m.sensor("chambers").adr[0]
    d.plugin_state[m.plugin_stateadr[0] + chambers.MODE] = chambers.MODE_PRESSURES
    for s, meas in zip(sp, ref, strict=True):
        d.ctrl[:] = s
        mujoco.mj_step(m, d, nstep=plant.cfg.steps_per_control)
        mujoco.mj_forward(m, d)  # sensors at the new state
        out = d.sensordata[adr : adr + chambers.SENSOR_DIM]
        np.testing.assert_array_equal(out[chambers.SENSOR_PRESSURE], meas.pressure_pa)
        np.testing.assert_array_equal(out[chambers.SENSOR_VALVE], meas.valve_state)
        assert out[16] == meas.angle_rad  # the ideal link passes the 4 ms old sample as is
    np.testing.assert_array_equal(d.qpos, plant.data.qpos)
    assert np.ptp([r.pressure_pa[0] for r in ref]) > 10e3


def test_rollout_and_batch_step_the_plugin_model_as_the_twin_does():
    plant, state = _armed()
    m, n = plant.model, plant.cfg.steps_per_control
    sp = _setpoints(10)
    ctrl = np.repeat(sp, n, axis=0)  # (steps, 6)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION  # holds ctrl, qfrc_applied and plugin_state
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d = mujoco.MjData(m)
    mujoco.mj_setState(m, d, state, spec)
    d.plugin_state[m.plugin_stateadr[0] + chambers.MODE] = chambers.MODE_PRESSURES
    init = np.empty(mujoco.mj_stateSize(m, full))
    mujoco.mj_getState(m, d, init, full)
    from mujoco import rollout

    states, _ = rollout.rollout(m, d, init, ctrl[None])
    for s in sp:
        plant.step(Command.pressures(s))
    qadr = 1  # FULLPHYSICS: time, then qpos
    np.testing.assert_array_equal(states[0, -1, qadr : qadr + m.nq], plant.data.qpos)
    # mujoco.batch: three twins, one of them this one, the others with other setpoints
    from mujoco import batch as mjbatch

    b = mjbatch.Batch(m, nsim=3, nthread=2, persistent=True)
    b.state[:] = state
    b.bind("plugin_state")[:, chambers.MODE] = chambers.MODE_PRESSURES
    b.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)
    twins = [TwinPlant(plant.cfg) for _ in range(3)]
    for t in twins:
        t.reset(InitialState.chamber_held(0, 30e3, settle_s=0.3))
    scale = np.array([1.0, 0.5, 1.3])[:, None]
    adr = m.sensor("chambers").adr[0]
    for s in sp:
        b.ctrl[:] = s[None] * scale
        b.step(nstep=n, stage=mujoco.mjtStage.mjSTAGE_VEL)
        got = b.sensordata[:, adr : adr + 6]
        for i, t in enumerate(twins):
            meas = t.step(Command.pressures(s * scale[i, 0]))
            np.testing.assert_array_equal(got[i], meas.pressure_pa)
    np.testing.assert_array_equal(b.qpos[0], plant.data.qpos)


def test_a_reset_model_is_idle_and_acts_as_plain_pressure_motors():
    plant = TwinPlant()
    m, d = plant.model, mujoco.MjData(plant.model)
    d.ctrl[0] = 20e3
    mujoco.mj_forward(m, d)
    assert d.plugin_state[m.plugin_stateadr[0] + chambers.ACTIVE] == 0.0
    assert d.actuator_force[0] == 20e3 and not d.qfrc_applied.any()


def test_rk4_runs_the_ctypes_loop():
    cfg = TwinConfig().with_overrides({"sim.integrator": "RK4", "sim.physics_dt_s": 2e-4})
    plant = TwinPlant(cfg)
    assert plant.native and not plant.plugin


def test_the_twin_switches_mujocos_profiler_timer_off():
    import ctypes

    TwinPlant()
    lib = sorted(gas_native._mujoco_dir().glob("libmujoco.so*"))[0]
    assert ctypes.c_void_p.in_dll(ctypes.CDLL(str(lib)), "mjcb_time").value is None
