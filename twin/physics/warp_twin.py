"""The batched twin on MuJoCo Warp: the body in ``mujoco_warp`` (float32), the gas as Warp
kernels (float64, ``warp_gas``), N worlds stepped together on a GPU, or on Warp's ``cpu`` device
(where it is tested; slow there: Warp launches each kernel for the whole batch).

Scope (what differs from ``BatchTwin``): the worlds share the body (one ``BodyConfig``, one
mjModel; MJWarp's per-world model fields are not wired) and differ in the pneumatics (supply,
conductances, valve delay, regulator band, ...) and in their commands; the sensor is the ideal
link (no latency, noise or drops); ``sample()`` gives each world's signed plate angle and
chamber pressures at the end of the period. Per physics step: the gas kernel (volumes from the
joint positions through the fixed tendons, the command, one gas step, the actuator controls =
gauge pressure at t_k), the explicit damping half, ``mujoco_warp.step``; at the period's end
``mujoco_warp.kinematics`` for the plate orientation. Kernels compile once into Warp's cache
(minutes on the cpu device the first time). Needs the extra ``softtwin[gpu]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from twin.physics.body import build_mjcf
from twin.physics.config import ConfigError, TwinConfig
from twin.physics.pneumatics import Gas
from twin.physics.twin_plant import TwinPlant
from twin.plant import CHAMBER_SPACING_RAD, N_CHAMBERS, InitialState, ValveState


def _warp():
    try:
        import mujoco_warp as mjw
        import warp as wp
    except ImportError as exc:
        raise ConfigError(
            f"the GPU path needs MuJoCo Warp; allowed: `pip install softtwin[gpu]` ({exc})"
        ) from None
    from twin.physics import warp_gas

    return wp, mjw, warp_gas


class WarpBatchTwin:
    """``len(cfgs)`` worlds of one body on Warp ``device`` ("cuda", "cpu"; None: Warp's default)."""

    def __init__(self, cfgs: Sequence[TwinConfig], device: str | None = None) -> None:
        wp, mjw, wg = _warp()
        if not cfgs:
            raise ConfigError("a batch of 0 twins; allowed: at least one config")
        c0 = cfgs[0]
        for c in cfgs:
            if c.body != c0.body or c.sim != c0.sim:
                raise ConfigError(
                    "the GPU path shares one body and one sim section between its worlds;"
                    " allowed: configs that differ in the pneumatics only"
                )
        if c0.sim.integrator == "RK4":
            raise ConfigError("sim.integrator = 'RK4'; allowed on the GPU path: Euler, implicit")
        self.wp, self.mjw, self.wg = wp, mjw, wg
        self.device = device or str(wp.get_device())
        self.cfgs, self.n = list(cfgs), len(cfgs)
        self.ref = TwinPlant(c0, plugin=False)  # the C twin: its settled state, split damping
        m = mujoco.MjModel.from_xml_string(build_mjcf(c0))
        m.actuator_ctrllimited[:] = 0
        m.dof_damping[:] = self.ref.model.dof_damping  # the implicit half (TwinPlant's split)
        self.model = m
        self._nstep, self._dt = c0.steps_per_control, c0.sim.physics_dt_s
        self._ten = [m.tendon(f"chamber{i}").id for i in range(N_CHAMBERS)]
        self._act = np.array([m.actuator(f"pressure{i}").id for i in range(N_CHAMBERS)])
        self._plate = m.body("plate").id
        coef = np.zeros((N_CHAMBERS, m.nq))
        for i, t in enumerate(self._ten):
            adr, num = m.tendon_adr[t], m.tendon_num[t]
            for w in range(adr, adr + num):
                coef[i, m.jnt_qposadr[m.wrap_objid[w]]] = m.wrap_prm[w]
        props = self.ref.props
        areas = getattr(props, "chamber_areas_m2", None)
        if areas is None:
            areas = [props.section.chamber_area_m2] * N_CHAMBERS
        prm = np.zeros((self.n, wg.NPARAM))
        for k, c in enumerate(cfgs):
            g = Gas(c.pneumatics)
            prm[k] = [g.p_atm, g.p_sup, g.c_in, g.c_out, g.b, g.t0, g.n, g.rho_atm, g.rho_sup,
                      g.band, g.delay, c.pneumatics.dead_volume_m3, c.body.length_m, g.c_wall,
                      self._dt]  # fmt: skip
        self._gas = [Gas(c.pneumatics) for c in cfgs]
        with wp.ScopedDevice(self.device):
            self.mw = mjw.put_model(m)
            self.dw = mjw.put_data(m, mujoco.MjData(m), nworld=self.n)
            f64, i32 = wp.float64, wp.int32
            self._prm = wp.array(prm, dtype=f64)
            self._area = wp.array(np.tile(areas, (self.n, 1)), dtype=f64)
            self._ten0 = wp.array(np.tile(self.ref._ten0, (self.n, 1)), dtype=f64)
            self._coef = wp.array(coef, dtype=f64)
            self._st = wp.zeros((self.n, N_CHAMBERS, 6), dtype=f64)
            self._ist = wp.zeros((self.n, N_CHAMBERS, 6), dtype=i32)
            self._pt = wp.zeros((self.n, N_CHAMBERS, wg.CAP), dtype=f64)
            self._ps = wp.zeros((self.n, N_CHAMBERS, wg.CAP), dtype=i32)
            self._mode = wp.zeros(self.n, dtype=i32)
            self._cmd = wp.zeros((self.n, N_CHAMBERS), dtype=f64)
            self._actw = wp.array(self._act.astype(np.int32), dtype=i32)
            self._damp = wp.array(self.ref._damp_explicit.astype(np.float32), dtype=wp.float32)
            self._obs = wp.zeros((self.n, N_CHAMBERS), dtype=f64)

    def reset(self, initial: InitialState) -> None:
        """Every world at the C twin's settled state for ``initial`` (cast to float32), the gas
        at the held pressures in the volumes of that state."""
        wp = self.wp
        self.ref.reset(initial)
        d = self.ref.data
        held = [float(p) for p in initial.held_pressure_pa]
        vols = self.ref.pneumatics.volumes_from_lengths(d.ten_length[self.ref._ten_ids])
        st = np.zeros((self.n, N_CHAMBERS, 6))
        ist = np.zeros((self.n, N_CHAMBERS, 6), dtype=np.int32)
        for k, g in enumerate(self._gas):
            for i in range(N_CHAMBERS):
                p = g.p_atm + held[i]
                st[k, i] = [p, p, g.mass(p, vols[i]), vols[i], vols[i], math.nan]
                v = int(ValveState.HOLD) if held[i] > 0 else int(ValveState.EXHAUST)
                ist[k, i] = [v, v, 0, 0, 1, 0]
        with wp.ScopedDevice(self.device):
            for name in ("qpos", "qvel"):
                getattr(self.dw, name).assign(np.tile(getattr(d, name), (self.n, 1)))
            self.dw.ctrl.assign(np.tile(d.ctrl, (self.n, 1)))
            self.dw.qfrc_applied.zero_()
            self.dw.qacc_warmstart.zero_()
            self.dw.time.zero_()
            self._st.assign(st)
            self._ist.assign(ist)
            self._mode.assign(np.full(self.n, 1, dtype=np.int32))
            self._cmd.assign(ist[:, :, 0].astype(float))

    def write_pressures(self, setpoints_pa: np.ndarray) -> None:
        """Gauge setpoints [Pa], (n, 6), for the next period of every world."""
        self._mode.assign(np.full(self.n, 2, dtype=np.int32))
        self._cmd.assign(np.asarray(setpoints_pa, dtype=float))

    def write_valves(self, states: np.ndarray) -> None:
        """Valve states (n, 6) of ``ValveState`` for the next period of every world."""
        self._mode.assign(np.full(self.n, 1, dtype=np.int32))
        self._cmd.assign(np.asarray(states, dtype=float))

    def advance(self) -> None:
        """One control period of every world."""
        wp, mjw, wg, dw = self.wp, self.mjw, self.wg, self.dw
        dims = (self.n, N_CHAMBERS)
        with wp.ScopedDevice(self.device):
            for _ in range(self._nstep):
                wp.launch(
                    wg.gas_step_kernel, dim=dims,
                    inputs=[self._prm, self._area, self._ten0, self._coef, dw.qpos, self._mode,
                            self._cmd, self._st, self._ist, self._pt, self._ps, self._actw,
                            dw.ctrl],
                )  # fmt: skip
                wp.launch(
                    wg.damping_kernel, dim=(self.n, self.model.nv),
                    inputs=[self._damp, dw.qvel, dw.qfrc_applied],
                )  # fmt: skip
                mjw.step(self.mw, dw)
        err = self._ist.numpy()[:, :, 5].copy()
        if err.any():
            raise ConfigError(f"the GPU gas failed (code {int(err.max())}) in a world")

    def sample(self, chamber: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(signed plate angle [rad] in the bending plane of ``chamber`` (n,), gauge pressures
        [Pa] (n, 6)) of every world now (the ideal link: the state at the period's end)."""
        wp, mjw, wg, dw = self.wp, self.mjw, self.wg, self.dw
        with wp.ScopedDevice(self.device):
            mjw.kinematics(self.mw, dw)
            wp.launch(
                wg.observe_kernel, dim=(self.n, N_CHAMBERS),
                inputs=[self._prm, self._area, self._ten0, self._coef, dw.qpos, self._st,
                        self._ist, self._obs],
            )  # fmt: skip
            quat = dw.xquat.numpy()[:, self._plate].astype(float)
            p = self._obs.numpy().copy()  # on the cpu device numpy() is a view
        w, x, y, z = quat.T
        nx, ny, nz = 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)
        angle = np.arctan2(np.hypot(nx, ny), nz)
        direction = np.where(angle > 0, np.arctan2(ny, nx), 0.0)
        away = chamber * CHAMBER_SPACING_RAD + math.pi
        return angle * np.cos(direction - away), p
