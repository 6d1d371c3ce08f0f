"""The MuJoCo twin as a ``twin.plant.Plant``: physics, pneumatics and the orientation sensor.

The gas, the valve delays and the regulator advance with the body at every physics step
t_k -> t_k + h, second order in h:

- the actuator controls (force = gauge pressure * chamber area) are the chamber pressures AT t_k:
  MuJoCo's Euler, implicit and implicitfast are semi-implicit Euler, the leapfrog with its kick
  at t_k (RK4, whose stages hold ctrl over the step, gets the step's mean pressure instead);
- the joint damping runs by the trapezoidal rule: half in the model (MuJoCo integrates it
  implicitly, at the step's end velocity), half applied at the step's start velocity;
- each step is ``mj_step2`` then ``mj_step1`` (``mj_step`` split in two, the same trajectory
  bit for bit), so after it the tendon lengths, the chamber volumes that follow them and the
  position and velocity sensors (quaternion, gyro) are those of the NEW state: a sample taken
  at t holds the state at t, and with latency 0 the measurement is the state at the end of the
  period. After a plain ``mj_step`` they would be one step old. The accelerometer extra comes
  from the last step's acceleration stage, i.e. it is the acceleration at t_end - h.

Three codes of one algorithm: by default the chambers are the MuJoCo engine plugin of
``_chambers.c`` (``twin.physics.chambers``) and a control period is ``mj_step2``, ``nstep - 1``
``mj_step`` calls and ``mj_step1`` on the one mjModel; under RK4 (or ``plugin=False``) the compiled
loop (``gas_native``) runs a whole control period in C through ctypes; ``pneumatics.Pneumatics``
is the same algorithm in Python (reference and fallback where no C compiler exists).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

import mujoco
import numpy as np

from twin.physics import chambers, gas_native
from twin.physics.board_regulator import BoardActuation, board_run_config, held_by_board
from twin.physics.body import BodyProperties, body_names, build_mjcf
from twin.physics.config import TwinConfig
from twin.physics.pneumatics import Gas, Pneumatics
from twin.physics.rest import held_pressures, settle_until_rest
from twin.physics.sensor import SensorLink
from twin.plant import (
    N_CHAMBERS,
    Command,
    CommandMode,
    InitialState,
    Measurement,
    PlantError,
    ValveState,
)


def _ids(model: mujoco.MjModel, kind: str, prefix: str, count: int) -> list[int]:
    """Ids of ``prefix0..prefixN-1`` (tendons or actuators)."""
    return [getattr(model, kind)(f"{prefix}{i}").id for i in range(count)]


class TwinPlant:
    """The built-in twin. ``control_period_s`` is an integer number of physics steps.

    ``native``: None picks the compiled gas when it builds, False forces pure Python.
    ``plugin``: None/True runs the compiled gas as the engine plugin (not under RK4), False as
    the ctypes loop. ``ring``: the plugin's latency ring [quaternions] (None: latency + 1; a
    batch of twins gives all the same size). ``accelerometer=False`` (plugin only): no
    accelerometer, ``extras["accel_m_s2"]`` NaN, the same trajectory ~11 % faster.
    """

    n_chambers = N_CHAMBERS
    regulates_pressure = True  # pressure setpoints are realised by its own valve regulator
    has_pressure_sensors = True
    reports_body_poses = True

    def __init__(
        self,
        cfg: TwinConfig | None = None,
        native: bool | None = None,
        plugin: bool | None = None,
        ring: int | None = None,
        accelerometer: bool = True,
    ) -> None:
        cfg = cfg or TwinConfig()
        # pneumatics.actuation = "board": the physics runs period by period of the board's
        # regulator tick and the board's regulator picks the valves (advance, _board_tick)
        self.control_period_s = cfg.sim.control_period_s
        self.board: BoardActuation | None = None
        if cfg.pneumatics.actuation == "board":
            cfg = board_run_config(cfg)
        self.cfg = cfg
        self.props = BodyProperties.of(self.cfg.body)
        lib = gas_native.load() if native is not False else None
        self._dt = self.cfg.sim.physics_dt_s
        self._latency_steps = round(self.cfg.sensor.latency_s / self._dt)
        self.plugin = lib is not None and plugin is not False and self.cfg.sim.integrator != "RK4"
        xml = build_mjcf(self.cfg)
        if self.plugin:
            xml = chambers.plugin_mjcf(xml, ring or self._latency_steps + 1, accelerometer)
        self.model = mujoco.MjModel.from_xml_string(xml)
        # pressures leave [atmosphere, supply] when the volume says so: no ctrl clipping
        self.model.actuator_ctrllimited[:] = 0
        self.data = mujoco.MjData(self.model)
        self._period_s = self.cfg.sim.control_period_s  # board actuation: one tick
        self._ticks = round(self.control_period_s / self._period_s)  # per control period
        self._nstep = self.cfg.steps_per_control
        self._ten_ids = _ids(self.model, "tendon", "chamber", N_CHAMBERS)
        self._act_ids = _ids(self.model, "actuator", "pressure", N_CHAMBERS)
        fresh = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, fresh)  # tendon lengths of the straight reference pose
        self._ten0 = fresh.ten_length[self._ten_ids].copy()
        self._warn0: list[int] | None = None  # MuJoCo's warning counts at the last reset
        areas = getattr(self.props, "chamber_areas_m2", None)
        if areas is None:
            areas = [self.props.section.chamber_area_m2] * N_CHAMBERS
        pc, length = self.cfg.pneumatics, self.cfg.body.length_m
        # RK4's stages hold ctrl over the step: it gets the step's mean pressure (see gas_step)
        self._rk4 = self.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
        if self.plugin:
            self.pneumatics = chambers.PluginPneumatics(
                self.model, self.data, Gas(pc), self._ten_ids
            )
        elif lib is not None:
            self.pneumatics = gas_native.NativePneumatics(
                lib, pc, list(areas), length, self._ten_ids, self._act_ids, self._rk4
            )
        else:
            self.pneumatics = Pneumatics(pc, list(areas), length, self._rk4)
        self.native = lib is not None
        self.sensor = SensorLink(self.cfg.sensor)
        self._sample_tilt = self.sensor.sample_tilt
        self._nominal_damping = self.model.dof_damping.copy()
        # Joint damping by the trapezoidal (Crank-Nicolson) rule. MuJoCo's Euler, implicit and
        # implicitfast integrate dof_damping backward (force at the step's END velocity), a
        # first-order error; half of it stays implicit and the other half is applied at the
        # step's START velocity (qfrc_applied), so the force is that of the mean velocity over
        # the step: second order, stable up to the same step (omega h < 2). RK4 keeps it all.
        self._damp_explicit = np.zeros(self.model.nv) if self._rk4 else 0.5 * self._nominal_damping
        self._damp_implicit = self._nominal_damping - self._damp_explicit
        self.model.dof_damping[:] = self._damp_implicit
        jnt = self.model.dof_jntid
        self._dof_stiffness = self.model.jnt_stiffness[jnt].copy()
        self._body_ids = [self.model.body(n).id for n in body_names(self.cfg)]
        self._quat_adr = self.model.sensor("imu_quat").adr[0]
        self._gyro_adr = self.model.sensor("imu_gyro").adr[0]
        has_accel = "imu_accel" in {self.model.sensor(i).name for i in range(self.model.nsensor)}
        self._accel_adr = self.model.sensor("imu_accel").adr[0] if has_accel else None
        self._history: deque[tuple[float, np.ndarray]] = deque(maxlen=self._latency_steps + 1)
        if self.plugin:
            chambers.write_params(
                self.model, Gas(pc), pc.dead_volume_m3, length, areas, self._ten0, self._dt,
                self._latency_steps, self._quat_adr, trapezoid_damping=True,
            )  # fmt: skip
            self._padr = int(self.model.sensor("chambers").adr[0])
            self._pstate = self.pneumatics.state
            # what each period touches, bound once (one ctypes call per period)
            self._ctrl, self._sd = self.data.ctrl, self.data.sensordata
            self._ch_period = lib.ch_period
            self._addr = (self.model._address, self.data._address, self._nstep)
            self._queued_valves = False
        elif self.native:
            pn = self.pneumatics
            adr = (self._quat_adr, self._gyro_adr, self._accel_adr)
            damp = None if self._rk4 else self._damp_explicit
            pn.attach(self.model, self.data, self._nstep, self._latency_steps, adr, damp)
            # what each period touches, bound once (one ctypes call per period)
            self._period, self._ctx = lib.gas_period, pn.ctx_address
            self._out, self._valve_out, self._queue = pn.out, pn.valve_out, pn.queue
        self._k = 0  # control periods since reset
        self._last: Measurement | None = None
        self.t0_s = 0.0

    # ---- Plant interface ----------------------------------------------------------------
    def reset(self, initial: InitialState | None = None) -> Measurement:
        """Hold the chambers at ``initial.held_pressure_pa``, settle, and start the clock at 0."""
        initial = initial or InitialState()
        held = held_pressures(initial, self.cfg.pneumatics.supply_pressure_pa)
        if held_by_board(self, self.cfg.pneumatics, held, initial.settle_s):  # the rig's way
            self.t0_s = self.read().t_s  # measurements are stamped since this instant [s]
            self._last = replace(self.read(), t_s=0.0)
            return self._last
        self.t0_s = 0.0  # the clock's origin [s, on the periods' clock]; held_by_board moves it
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.ctrl[self._act_ids] = held
        if initial.settle_s > 0:
            # Settle, first mode about critically damped, the damping implicit whatever the
            # integrator (only the rest matters; RK4 would diverge in the stiff modes).
            integrator = m.opt.integrator
            m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
            m.dof_damping[:] = critical = self._dof_stiffness * (2.0 / self._omega1_estimate())
            mujoco.mj_step(m, d, nstep=max(1, round(initial.settle_s / self._dt)))
            settle_until_rest(
                self.cfg, m, d, self._act_ids, self._quat_adr, critical, initial.settle_s
            )
            m.dof_damping[:] = self._damp_implicit
            m.opt.integrator = integrator
            self._check(0.0, -1)
        d.qvel[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        d.time = 0.0
        mujoco.mj_forward(m, d)
        valves = [int(ValveState.HOLD) if p > 0 else int(ValveState.EXHAUST) for p in held]
        if self.cfg.pneumatics.actuation == "board":  # as if the host had set the held pressures
            self.board = BoardActuation.of(self.cfg.pneumatics, valves, held)
        lengths = d.ten_length[self._ten_ids]
        if self.plugin:
            self.pneumatics.arm(held, lengths, valves)
            mujoco.mj_forward(m, d)  # the stages again, with the plugin's forces and sensor
            self._queued_valves = False
        else:
            self.pneumatics.reset(held, lengths, self._ten0, valves, self._dt)
        self._warn0 = [int(w) for w in d.warning.number]
        self.sensor.reset()
        self._history.clear()
        self._snapshot()
        if self.native and not self.plugin:
            self.pneumatics.ring[0] = self._history[0][1]
        self._k = 0
        self._last = self._measure()
        return self._last

    def write(self, command: Command) -> None:
        if self.board is not None:  # the board takes the command; setpoints stay with it
            self.board.command(command.mode is CommandMode.PRESSURE, list(command.values))
            if command.mode is CommandMode.PRESSURE:
                return
        self._write(command)

    def _write(self, command: Command) -> None:
        valves = command.mode is CommandMode.VALVES
        if self.plugin:  # ctrl and the mode; the plugin applies them in the next step
            if self._queued_valves:  # a valve command not stepped yet is applied first
                self.pneumatics._apply_now()
            if valves:
                self._pstate[chambers.MODE] = chambers.MODE_VALVES
            else:
                self._pstate[chambers.MODE] = chambers.MODE_PRESSURES
            self._ctrl[self._act_ids] = command.values
            self._queued_valves = valves
        elif self.native:  # applied at the start of the next period, in C
            self._queue(
                gas_native.CMD_VALVES if valves else gas_native.CMD_PRESSURES, command.values
            )
        elif valves:
            self.pneumatics.command_valves(command.values.tolist())
        else:
            self.pneumatics.command_pressures(command.values)

    def write_at(self, command: Command, offset_s: float) -> None:
        """``write`` for a valve command that acts ``offset_s`` [s] after the start of the
        next period, 0 <= offset_s < control period (its switches land offset_s + the valve
        delay after that start, to the sub-step: the gas splits the step's flow at the switch).
        A board applies a command when it arrives, within its period: calibration replays a
        rig log's recorded apply times with it. Valve commands only."""
        if command.mode is not CommandMode.VALVES:
            raise ValueError("write_at: valve commands only; allowed: Command.valves(...)")
        if not 0.0 <= offset_s < self.control_period_s:
            raise ValueError(
                f"offset_s = {offset_s:g} s; allowed: 0 to the control period"
                f" {self.control_period_s:g} s (excluded)"
            )
        if self.plugin:
            if self._queued_valves:  # a valve command not stepped yet is applied first
                self.pneumatics._apply_now()
            self._queued_valves = False
        self.pneumatics.command_valves(command.values.tolist(), float(offset_s))

    def advance(self) -> None:
        """One control period: the physics steps with the gas advancing between them (with
        board actuation: tick by tick, the board's regulator choosing the valves at each)."""
        if self.board is None:
            self._advance_period()
            return
        for _ in range(self._ticks):
            self._board_tick()
            self._advance_period()
        if self.t0_s:
            self._last = replace(self._last, t_s=self._last.t_s - self.t0_s)  # type: ignore[arg-type]

    def _board_tick(self) -> None:
        """The board's regulator on the chamber pressures as its ADC reads them now."""
        m = self._last if self._last is not None else self._measure()
        if self.board.tick_pa(m.pressure_pa, self._k * self._period_s):
            self._write(Command.valves(self.board.valves))

    def _advance_period(self) -> None:
        if self.plugin:
            self._ch_period(*self._addr)  # mj_step2, nstep - 1 mj_step, mj_step1 (the new state)
            self._queued_valves = False
            self._check_plugin()
            self._k += 1
            self._last = self._measure_plugin()
            return
        if self.native:
            rc = self._period(self._ctx)
            if rc:
                self._fail(rc, self._k * self._period_s + self.pneumatics.steps_done * self._dt)
            self._k += 1
            self._last = self._measure_native()
            return
        m, d, pn, n = self.model, self.data, self.pneumatics, self._nstep
        track = self._latency_steps > 0
        ctrl, act, ten = d.ctrl, self._act_ids, self._ten_ids
        step = mujoco.mj_step if self._rk4 else mujoco.mj_step2  # mj_step2 runs RK4 as Euler
        damp, qfrc, qvel = self._damp_explicit, d.qfrc_applied, d.qvel
        for _ in range(n):
            ctrl[act] = pn.gas_step()
            np.multiply(damp, qvel, out=qfrc)
            np.negative(qfrc, out=qfrc)
            step(m, d)
            mujoco.mj_step1(m, d)  # tendon lengths and sensors at the new state
            pn.follow_volume(d.ten_length[ten].tolist())
            if track:
                self._snapshot()
        self._check(self._k * self._period_s + n * self._dt, 0)
        self._k += 1
        if not track:
            self._snapshot()
        self._last = self._measure()

    # ---- divergence ---------------------------------------------------------------------
    def _check(self, t: float, rc: int) -> None:
        """Raise ``PlantError`` on a MuJoCo warning or a non-finite state (Python path)."""
        d = self.data
        base = self._warn0 if rc == 0 else None
        counts = [int(w) for w in d.warning.number]
        for w, c in enumerate(counts):
            if c != (base[w] if base else 0):
                self._fail(gas_native.GAS_WARNING + w, t)
        if not (np.isfinite(d.qvel).all() and np.isfinite(self.pneumatics.p_abs).all()):
            self._fail(2, t)

    def _check_plugin(self) -> None:
        """Raise ``PlantError`` on the plugin's error, a MuJoCo warning or a non-finite state."""
        s, t_end = self._pstate, (self._k + 1) * self._period_s
        if s[chambers.ACTIVE] and not s[chambers.ERROR]:
            return  # the common case, two reads (a divergence resets mjData: the plugin idles)
        rc = int(s[chambers.ERROR])
        if rc and rc < chambers.ERR_WARNING:
            self._fail(rc if rc < chambers.ERR_CONFIG else 2, s[chambers.ERRSTEP] * self._dt)
        t = s[chambers.ERRSTEP] * self._dt if rc else t_end
        self._check(t, 0)
        self._fail(2, t)

    def _fail(self, rc: int, t: float) -> None:
        b, dt = self.cfg.body, float(self.model.opt.timestep)
        if rc >= gas_native.GAS_WARNING:
            what = f"MuJoCo warning {mujoco.mjtWarning(rc - gas_native.GAS_WARNING).name}"
        elif rc == 1:
            raise PlantError(f"at t = {t:.4f} s: more valve switches in flight than the twin holds")
        else:
            what = "a non-finite state"
        raise PlantError(
            f"the physics diverged at t = {t:.4f} s ({what}): sim.physics_dt_s = {dt:g} s is"
            f" likely too large for body.n_segments = {b.n_segments}"
            f" with body.damping_beta_s = {b.damping_beta_s:g} s (zero damping?); use a smaller"
            " step or fewer segments"
        )

    def read(self) -> Measurement:
        if self._last is None:
            raise RuntimeError("read() before reset(): call reset(InitialState(...)) first")
        return self._last

    def close(self) -> None:
        self.pneumatics.command_valves([int(ValveState.EXHAUST)] * N_CHAMBERS)

    def step(self, command: Command) -> Measurement:
        """write + advance + read."""
        self.write(command)
        self.advance()
        return self._last  # type: ignore[return-value]

    # ---- extras -------------------------------------------------------------------------
    def body_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions (nb, 3) [m] and orientations (nb, 4) wxyz of the moving bodies."""
        ids = self._body_ids
        return self.data.xpos[ids].copy(), self.data.xquat[ids].copy()

    def kinetic_plus_potential_j(self) -> float:
        """Total mechanical energy [J]: kinetic + gravity + joint springs (energy check)."""
        m, d = self.model, self.data
        saved = m.opt.enableflags
        m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
        mujoco.mj_energyPos(m, d)
        mujoco.mj_energyVel(m, d)
        m.opt.enableflags = saved
        return float(d.energy[0] + d.energy[1])

    def _omega1_estimate(self) -> float:
        """Cantilever with tip mass, Rayleigh quotient with the static shape [rad/s]."""
        b, p = self.cfg.body, self.props
        k_tip = 3.0 * p.bending_stiffness_nm2 / b.length_m**3
        return math.sqrt(k_tip / (b.plate_mass_kg + 0.236 * p.body_mass_kg))

    def _snapshot(self) -> None:
        s = self.data.sensordata
        self._history.append((self.data.time, s[self._quat_adr : self._quat_adr + 4].copy()))

    def _measure_native(self) -> Measurement:
        """The measurement from the outputs ``gas_period`` left (layout: ``gas_ctx`` in _gas.c)."""
        o = self._out.copy()  # the measurement's own arrays are views of this copy
        angle, direction, taken, time = o[16:20].tolist()
        if self._latency_steps == 0:
            t_taken = time
        elif taken == 0:
            t_taken = 0.0  # the snapshot at reset
        else:
            kp, j = divmod(int(taken) - 1, self._nstep)
            t_taken = kp * self._period_s + (j + 1) * self._dt
        t_read = self._k * self._period_s
        angle, direction, fresh, age = self._sample_tilt(t_taken, t_read, angle, direction)
        return Measurement(
            t_s=t_read,
            angle_rad=angle,
            direction_rad=direction,
            pressure_pa=o[0:6],
            valve_state=self._valve_out.copy(),
            fresh=fresh,
            sample_age_s=max(age, 0.0),
            extras={"quat_wxyz": o[6:10], "gyro_rad_s": o[10:13], "accel_m_s2": o[13:16]},
        )

    def _measure_plugin(self) -> Measurement:
        """The measurement from the plugin's sensor (layout: ``chambers.SENSOR_*``)."""
        m = chambers.measurement(
            self._sd, self._padr, self._gyro_adr, self._accel_adr, self._k, self._nstep,
            self._latency_steps, self._period_s, self._dt, self._sample_tilt,
        )  # fmt: skip
        if not math.isfinite(float(m.pressure_pa.sum())):
            self._fail(2, m.t_s)
        return m

    def _measure(self) -> Measurement:
        t_read = self._k * self._period_s
        # the oldest snapshot is latency_s old once the history is full
        t_taken, quat = self._history[0]
        angle, direction, fresh, age = self.sensor.sample(t_taken, t_read, quat)
        s = self.data.sensordata
        return Measurement(
            t_s=t_read,
            angle_rad=angle,
            direction_rad=direction,
            pressure_pa=np.asarray(self.pneumatics.gauge()),
            valve_state=np.asarray(self.pneumatics.valve, dtype=np.int8),
            fresh=fresh,
            sample_age_s=max(age, 0.0),
            extras={
                "quat_wxyz": quat,
                "gyro_rad_s": s[self._gyro_adr : self._gyro_adr + 3].copy(),
                "accel_m_s2": chambers.accel(s, self._accel_adr),
            },
        )
