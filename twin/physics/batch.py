"""N twins advanced together one control period at a time: ``mujoco.batch`` on the plugin model.

Each twin (a *lane*) has its own config (parameters, sensor link, latency), its own compiled
model and its own measurement; what the lanes share is the model's structure (segments, shear,
physics step, control period, not RK4), checked up front. The physics of every lane, gas,
valves, regulator and latency ring included, runs in C on ``nthread`` threads of one persistent
``mujoco.batch.Batch`` (the lanes' models through ``set_models``); Python does, per period, the
sensor link of each lane (noise and drops, seeded per lane as in ``TwinPlant``) and whatever
drives the lanes. A lane's numbers are those of ``TwinPlant(cfg)`` run alone, bit for bit
(``tests/test_twin_batch.py``): the reset is ``TwinPlant.reset`` itself (run once per distinct
config, its state copied into every lane of that config), and a period is ``mj_step`` x nstep,
then the position and velocity stages, as ``TwinPlant.advance``.

Memory (RSS, measured, default 5 segments): ~0.2 MB per lane (its mjData) and ~0.65 MB more per
distinct config (its compiled model and the ``TwinPlant`` that settles it): 1000 lanes of one
config 190 MB, 1000 lanes of 1000 configs 840 MB; a robustness chunk (32 draws x 4 controllers)
~45 MB. ``scripts/bench.py batch`` measures it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from twin.physics import chambers
from twin.physics.config import ConfigError, TwinConfig
from twin.physics.sensor import SensorLink, tilt_from_quat
from twin.physics.twin_plant import TwinPlant
from twin.plant import (
    CHAMBER_SPACING_RAD,
    N_CHAMBERS,
    Command,
    CommandMode,
    InitialState,
    Measurement,
    PlantError,
)

_SHARED = ("sim.physics_dt_s", "sim.control_period_s", "sim.integrator", "body.n_segments")
_VEL = mujoco.mjtStage.mjSTAGE_VEL
_INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION


def _get(cfg: TwinConfig, key: str):
    section, name = key.split(".")
    return getattr(getattr(cfg, section), name)


class BatchTwin:
    """``len(cfgs)`` twins stepped together (see the module docstring).

    ``nthread``: threads of the batch (including the caller's). Lanes with equal configs share
    one compiled model and one settling at reset. ``accelerometer``: keep the accelerometer
    (default: dropped, ``extras["accel_m_s2"]`` NaN; it costs ~11 % of a step).
    """

    def __init__(
        self, cfgs: Sequence[TwinConfig], nthread: int = 1, accelerometer: bool = False
    ) -> None:
        if not cfgs:
            raise ConfigError("a batch of 0 twins; allowed: at least one config")
        if int(nthread) != nthread or nthread < 1:
            raise ConfigError(f"nthread = {nthread!r}; allowed: an integer >= 1")
        first = cfgs[0]
        for cfg in cfgs:
            for key in _SHARED:
                if _get(cfg, key) != _get(first, key):
                    raise ConfigError(
                        f"{key} = {_get(cfg, key)!r} in one twin and {_get(first, key)!r} in"
                        " another; allowed: the same in every twin of a batch"
                    )
            if cfg.body.shear != first.body.shear:
                raise ConfigError("body.shear differs between twins; allowed: the same in all")
        if any(c.pneumatics.actuation != "ideal" for c in cfgs):
            # the board's regulator runs in Python at its own tick (board_regulator.py), not in
            # the chambers plugin: a batch would silently run the ideal regulator instead
            raise ConfigError(
                "pneumatics.actuation = 'board'; allowed in a batch: 'ideal' (run board-actuated"
                " twins one at a time)",
                keys=("pneumatics.actuation",),
            )
        if first.sim.integrator == "RK4":
            raise ConfigError("sim.integrator = 'RK4'; allowed in a batch: Euler, implicit(fast)")
        dt = first.sim.physics_dt_s
        ring = 1 + max(round(c.sensor.latency_s / dt) for c in cfgs)
        self.cfgs = list(cfgs)
        self.n = len(cfgs)
        # one TwinPlant (compiled model + its own mjData for the reset) per distinct config
        self._group: list[int] = []
        self.plants: list[TwinPlant] = []
        index: dict[object, int] = {}
        for cfg in cfgs:
            key = _key(cfg)
            if key not in index:
                index[key] = len(self.plants)
                plant = TwinPlant(cfg, plugin=True, ring=ring, accelerometer=accelerometer)
                self.plants.append(plant)
            self._group.append(index[key])
        p0 = self.plants[0]
        if not p0.plugin:
            raise PlantError("the chambers plugin is unavailable (no C compiler): no batch")
        self.control_period_s = p0.control_period_s
        self._nstep, self._dt = p0._nstep, p0._dt
        self._padr, self._quat_adr = p0._padr, p0._quat_adr
        self._gyro_adr, self._accel_adr = p0._gyro_adr, p0._accel_adr
        self._act_ids = p0._act_ids
        self._sadr = int(p0.model.plugin_stateadr[0])
        models = [self.plants[g].model for g in self._group]
        self.batch = mjbatch.Batch(p0.model, nsim=self.n, nthread=int(nthread), persistent=True)
        self.batch.set_models(models)
        self._models = models  # kept alive while the batch runs on them
        self._latency = [round(c.sensor.latency_s / dt) for c in cfgs]
        self.sensors = [SensorLink(c.sensor) for c in cfgs]
        self._ideal = [
            c.sensor.noise_std_rad == 0
            and c.sensor.bias_rad == 0
            and c.sensor.drop_probability == 0
            for c in cfgs
        ]
        self._ctrl = self.batch.bind("ctrl")
        self._pstate = self.batch.bind("plugin_state")
        self._k = 0

    # ---- the lanes ----------------------------------------------------------------------
    def reset(self, initial: InitialState | Sequence[InitialState]) -> list[Measurement]:
        """Every lane to ``initial`` (one for all, or one per lane) as ``TwinPlant.reset``."""
        inits = [initial] * self.n if isinstance(initial, InitialState) else list(initial)
        if len(inits) != self.n:
            raise ValueError(f"{len(inits)} initial states for {self.n} twins; allowed: equal")
        done: dict[tuple[int, InitialState], np.ndarray] = {}
        rows = self.batch.state
        for i, (g, ini) in enumerate(zip(self._group, inits, strict=True)):
            key = (g, ini)
            if key not in done:
                p = self.plants[g]
                p.reset(ini)
                st = np.empty(mujoco.mj_stateSize(p.model, _INTEGRATION))
                mujoco.mj_getState(p.model, p.data, st, _INTEGRATION)
                done[key] = st
            rows[i] = done[key]
        # all stages (the accelerometer of the first sample), then the position and velocity
        # stages again: a persistent batch continues its next step from the last stage computed
        self.batch.forward(stage=mujoco.mjtStage.mjSTAGE_ACC)
        self.batch.forward(stage=_VEL)
        for s in self.sensors:
            s.reset()
        self._k = 0
        return self._measure()

    def write(self, commands: Sequence[Command]) -> None:
        """One command per lane for the next period (applied by the plugin at its first step)."""
        if len(commands) != self.n:
            raise ValueError(f"{len(commands)} commands for {self.n} twins; allowed: equal")
        for i, c in enumerate(commands):
            valves = c.mode is CommandMode.VALVES
            self._pstate[i, chambers.MODE] = (
                chambers.MODE_VALVES if valves else chambers.MODE_PRESSURES
            )
            self._ctrl[i, self._act_ids] = c.values

    def write_pressures(self, setpoints_pa: np.ndarray) -> None:
        """Gauge setpoints [Pa], (n, 6), for every lane (what ``Command.pressures`` checks)."""
        sp = np.asarray(setpoints_pa, dtype=float)
        if sp.shape != (self.n, N_CHAMBERS) or not np.isfinite(sp).all():
            raise ValueError(
                f"pressure setpoints of shape {sp.shape}; allowed: ({self.n}, 6) finite values"
            )
        self._pstate[:, chambers.MODE] = chambers.MODE_PRESSURES
        self._ctrl[:, self._act_ids] = sp

    def advance(self) -> list[Measurement]:
        """One control period of every lane; their measurements."""
        self.advance_raw()
        return self._measure()

    def advance_raw(self) -> None:
        """One control period of every lane (read them with ``link_samples``, ``pressures``,
        ``valves``, ``true_signed_angles``)."""
        self.batch.step(nstep=self._nstep, stage=_VEL)
        self._k += 1
        bad = (self._pstate[:, chambers.ACTIVE] == 0) | (self._pstate[:, chambers.ERROR] != 0)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise PlantError(
                f"twin {i} of the batch diverged or failed in the period ending at"
                f" t = {self._k * self.control_period_s:.4f} s (plugin error"
                f" {int(self._pstate[i, chambers.ERROR])}); run it alone with TwinPlant for the"
                " message"
            )

    def _measure(self) -> list[Measurement]:
        sd = self.batch.sensordata
        out = []
        q = self._quat_adr
        for i in range(self.n):
            if self._k == 0:  # the reset's sample, as TwinPlant takes it (its Python tilt)
                link = self.sensors[i]
                angle, direction, fresh, age = link.sample(0.0, 0.0, sd[i, q : q + 4].copy())
                o = sd[i, self._padr : self._padr + chambers.SENSOR_DIM].copy()
                out.append(
                    Measurement(
                        0.0, angle, direction, o[0:6], o[6:12].astype(np.int8), fresh,
                        max(age, 0.0), extras={
                            "quat_wxyz": sd[i, q : q + 4].copy(),
                            "gyro_rad_s": sd[i, self._gyro_adr : self._gyro_adr + 3].copy(),
                            "accel_m_s2": chambers.accel(sd[i], self._accel_adr),
                        },
                    )
                )  # fmt: skip
                continue
            m = chambers.measurement(
                sd[i], self._padr, self._gyro_adr, self._accel_adr, self._k, self._nstep,
                self._latency[i], self.control_period_s, self._dt, self.sensors[i].sample_tilt,
            )  # fmt: skip
            out.append(m)
        return out

    def link_samples(self) -> tuple[list, list, list, list, list]:
        """(t_read, angle, direction, fresh, age) of every lane's sample now, through its link:
        ``measurement``'s numbers, ideal links without a Python call per lane."""
        sd = self.batch.sensordata
        k, n = self._k, self._nstep
        period = self.control_period_s
        t_read = k * period
        raw_a = sd[:, self._padr + 16].tolist()
        raw_d = sd[:, self._padr + 17].tolist()
        taken_at: dict[int, float] = {}
        for lat in set(self._latency):
            taken = k * n - lat
            if lat == 0:
                taken_at[lat] = t_read
            elif taken <= 0:
                taken_at[lat] = 0.0
            else:
                kp, j = divmod(taken - 1, n)
                taken_at[lat] = kp * period + (j + 1) * self._dt
        fresh, age = [True] * self.n, [0.0] * self.n
        for i in range(self.n):
            t_taken = taken_at[self._latency[i]]
            if self._ideal[i]:
                age[i] = max(t_read - t_taken, 0.0)
                continue
            a, d, f, g = self.sensors[i].sample_tilt(t_taken, t_read, raw_a[i], raw_d[i])
            raw_a[i], raw_d[i], fresh[i], age[i] = a, d, f, max(g, 0.0)
        return [t_read] * self.n, raw_a, raw_d, fresh, age

    def pressures(self) -> np.ndarray:
        """(n, 6) gauge pressures [Pa] now."""
        return self.batch.sensordata[:, self._padr : self._padr + N_CHAMBERS].copy()

    def valves(self) -> np.ndarray:
        """(n, 6) applied valve states now."""
        a = self._padr + N_CHAMBERS
        return self.batch.sensordata[:, a : a + N_CHAMBERS].astype(np.int8)

    def true_signed_angles(self, chambers_idx: Sequence[int]) -> np.ndarray:
        """The TRUE plate angle [rad] of each lane in the bending plane of its chamber (no
        link), now: what ``robustness.TrueAngleRecorder`` records."""
        sd = self.batch.sensordata
        q = self._quat_adr
        out = np.empty(self.n)
        for i, c in enumerate(chambers_idx):
            angle, direction = tilt_from_quat(sd[i, q : q + 4])
            out[i] = angle * math.cos(direction - (c * CHAMBER_SPACING_RAD + math.pi))
        return out

    def memory_bytes(self) -> int:
        """Bytes allocated for the lanes' mjData (buffer + arena, persistent batch) and the
        distinct models (their buffers; the TwinPlant of each keeps one more mjData)."""
        p = self.plants[0]
        data = int(p.data.nbuffer) + int(p.data.narena)
        return self.n * data + len(self.plants) * (int(p.model.nbuffer) + data)


def _ideal(cfg: TwinConfig) -> bool:
    """A link that passes the sample unchanged (no noise, bias or drops)."""
    s = cfg.sensor
    return s.noise_std_rad == 0 and s.bias_rad == 0 and s.drop_probability == 0


def _key(cfg: TwinConfig) -> object:
    try:
        hash(cfg)
        return cfg
    except TypeError:
        return cfg.to_toml()


def run_open_loop(
    cfgs: Sequence[TwinConfig],
    initial: InitialState,
    commands: Sequence[Command] | Sequence[Sequence[Command]],
    chamber: int = 0,
    nthread: int = 1,
) -> dict[str, np.ndarray]:
    """Every twin of ``cfgs`` from ``initial`` through the same ``commands`` (one per period; or
    one list per twin), together: arrays (twins, periods + 1[, 6]) of ``t_s``, ``angle_rad``,
    ``direction_rad``, ``signed_angle_rad`` (bending plane of ``chamber``), ``pressure_pa``,
    ``valve_state``, ``fresh``: what ``TwinPlant(cfg)`` measures run alone (a finite-difference
    Jacobian is cfgs = [p, p + h_1 e_1, ...])."""
    bt = BatchTwin(cfgs, nthread)
    n = len(cfgs)
    per_twin = bool(commands) and not isinstance(commands[0], Command)
    steps = len(commands[0]) if per_twin else len(commands)
    out = {
        "t_s": np.zeros((n, steps + 1)),
        "angle_rad": np.zeros((n, steps + 1)),
        "direction_rad": np.zeros((n, steps + 1)),
        "signed_angle_rad": np.zeros((n, steps + 1)),
        "pressure_pa": np.zeros((n, steps + 1, N_CHAMBERS)),
        "valve_state": np.zeros((n, steps + 1, N_CHAMBERS), dtype=np.int8),
        "fresh": np.ones((n, steps + 1), dtype=bool),
    }
    for k, ms in enumerate(_open_loop_samples(bt, initial, commands, per_twin, steps)):
        for i, m in enumerate(ms):
            out["t_s"][i, k] = m.t_s
            out["angle_rad"][i, k] = m.angle_rad
            out["direction_rad"][i, k] = m.direction_rad
            out["signed_angle_rad"][i, k] = m.signed_angle_rad(chamber)
            out["pressure_pa"][i, k] = m.pressure_pa
            out["valve_state"][i, k] = m.valve_state
            out["fresh"][i, k] = m.fresh
    return out


def _open_loop_samples(bt: BatchTwin, initial, commands, per_twin: bool, steps: int):
    yield bt.reset(initial)
    for k in range(steps):
        bt.write([c[k] for c in commands] if per_twin else [commands[k]] * bt.n)
        yield bt.advance()
