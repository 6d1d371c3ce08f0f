"""The MuJoCo twin as a ``twin.plant.Plant``: physics, pneumatics and the orientation sensor."""

from __future__ import annotations

import math
from collections import deque

import mujoco
import numpy as np

from twin.physics.body import BodyProperties, body_names, build_mjcf
from twin.physics.config import TwinConfig
from twin.physics.pneumatics import Pneumatics
from twin.physics.sensor import SensorLink
from twin.plant import N_CHAMBERS, Command, CommandMode, InitialState, Measurement, ValveState


class TwinPlant:
    """The built-in twin. ``control_period_s`` is an integer number of physics steps."""

    n_chambers = N_CHAMBERS
    regulates_pressure = True  # pressure setpoints are realised by its own valve regulator
    has_pressure_sensors = True
    reports_body_poses = True

    def __init__(self, cfg: TwinConfig | None = None) -> None:
        self.cfg = cfg or TwinConfig()
        self.props = BodyProperties.of(self.cfg.body)
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(self.cfg))
        self.data = mujoco.MjData(self.model)
        self.control_period_s = self.cfg.sim.control_period_s
        self._dt = self.cfg.sim.physics_dt_s
        pc = self.cfg.pneumatics
        self._pn_step = pc.pneumatic_step_s
        self._chunk = pc.coupling_step_s
        self._phys_per_chunk = round(self._chunk / self._dt)
        self._sub_per_chunk = round(self._chunk / self._pn_step)
        self._chunks_per_ctrl = round(self.control_period_s / self._chunk)
        self.pneumatics = Pneumatics(self.cfg.pneumatics, self.props.section.chamber_area_m2)
        self.sensor = SensorLink(self.cfg.sensor)
        self._length = self.cfg.body.length_m  # chamber length = L + fixed-tendon elongation
        self._nominal_damping = self.model.dof_damping.copy()
        jnt = self.model.dof_jntid
        self._dof_stiffness = self.model.jnt_stiffness[jnt].copy()
        self._body_ids = [self.model.body(n).id for n in body_names(self.cfg)]
        self._quat_adr = self.model.sensor("imu_quat").adr[0]
        self._gyro_adr = self.model.sensor("imu_gyro").adr[0]
        self._accel_adr = self.model.sensor("imu_accel").adr[0]
        self._latency_steps = round(self.cfg.sensor.latency_s / self._chunk)
        self._history: deque[tuple[float, np.ndarray]] = deque(maxlen=self._latency_steps + 1)
        self._k = 0  # control periods since reset
        self._last: Measurement | None = None

    # ---- Plant interface ----------------------------------------------------------------
    def reset(self, initial: InitialState | None = None) -> Measurement:
        """Hold the chambers at ``initial.held_pressure_pa``, settle, and start the clock at 0."""
        initial = initial or InitialState()
        held = [float(p) for p in initial.held_pressure_pa]
        if len(held) != N_CHAMBERS:
            raise ValueError(f"held_pressure_pa has {len(held)} values; allowed: {N_CHAMBERS}")
        sup = self.cfg.pneumatics.supply_pressure_pa
        for i, p in enumerate(held):
            if not (math.isfinite(p) and 0.0 <= p <= sup):
                raise ValueError(
                    f"held pressure of chamber {i} = {p / 1e3:g} kPa; allowed: 0 to the supply"
                    f" pressure {sup / 1e3:g} kPa"
                )
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.ctrl[:] = held
        if initial.settle_s > 0:
            # Settle with the first mode about critically damped (a run starts from rest).
            m.dof_damping[:] = self._dof_stiffness * (2.0 / self._omega1_estimate())
            mujoco.mj_step(m, d, nstep=max(1, round(initial.settle_s / self._dt)))
            m.dof_damping[:] = self._nominal_damping
        d.qvel[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        d.time = 0.0
        mujoco.mj_forward(m, d)
        valves = [int(ValveState.HOLD) if p > 0 else int(ValveState.EXHAUST) for p in held]
        self.pneumatics.reset(
            held, self.pneumatics.volumes_from_lengths(d.ten_length + self._length), valves
        )
        self.sensor.reset()
        self._history.clear()
        self._snapshot()
        self._k = 0
        self._last = self._measure()
        return self._last

    def write(self, command: Command) -> None:
        if command.mode is CommandMode.VALVES:
            self.pneumatics.command_valves([int(v) for v in command.values])
        else:
            self.pneumatics.command_pressures([float(v) for v in command.values])

    def advance(self) -> None:
        m, d, pn = self.model, self.data, self.pneumatics
        nphys, nsub, h = self._phys_per_chunk, self._sub_per_chunk, self._pn_step
        track = self._latency_steps > 0
        ctrl = d.ctrl
        atm = pn.p_atm
        n_chunks = self._chunks_per_ctrl
        for c in range(n_chunks):
            if not track and pn.quiescent():
                # vented chambers stay at atmosphere: step the rest of the period in one call
                ctrl[:] = 0.0
                mujoco.mj_step(m, d, nstep=nphys * (n_chunks - c))
                pn.idle(self._chunk * (n_chunks - c))
                break
            # chamber forces held over the chunk; the gas follows the chamber lengths within it
            ctrl[:] = [p - atm for p in pn.p_abs]
            start = (d.ten_length + self._length).tolist()
            mujoco.mj_step(m, d, nstep=nphys)
            end = (d.ten_length + self._length).tolist()
            pn.advance(h, nsub, start, end)
            if track:
                self._snapshot()
        ctrl[:] = [p - atm for p in pn.p_abs]
        self._k += 1
        if not track:
            self._snapshot()
        self._last = self._measure()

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

    def _measure(self) -> Measurement:
        t_read = self._k * self.control_period_s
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
                "accel_m_s2": s[self._accel_adr : self._accel_adr + 3].copy(),
            },
        )
