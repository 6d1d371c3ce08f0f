"""The batched twin on MuJoCo Warp: the body in ``mujoco_warp`` (float32), the gas as Warp
kernels (float64, ``warp_gas``), N worlds stepped together on a GPU, or on Warp's ``cpu`` device
(where it is tested; slow there: Warp launches each kernel for the whole batch).

Scope (what differs from ``BatchTwin``): the worlds share the structure (sim section,
segments, shear) and may differ in every other body parameter (MJWarp's per-world model fields,
set from each config's compiled model) and in the pneumatics and their commands; the sensor is
the ideal link (no latency, noise or drops); ``sample()`` gives each world's signed plate angle
and chamber pressures at the end of the period. Per physics step: the gas kernel (volumes from
the joint positions through the fixed tendons, the command, one gas step, the actuator controls
= gauge pressure at t_k), the explicit damping half, ``mujoco_warp.step``; at the period's end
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


def _differing_fields(mjw, models) -> list[str]:
    """The MJWarp model fields that may be per world ("*" leading dimension) and whose values
    differ between the compiled ``models``."""
    import dataclasses

    from mujoco_warp._src import types as mjw_types

    out = []
    for f in dataclasses.fields(mjw_types.Model):
        shape = getattr(f.type, "shape", ())
        if not shape or shape[0] != "*" or not hasattr(models[0], f.name):
            continue
        first = np.asarray(getattr(models[0], f.name))
        if first.dtype.kind != "f":
            continue
        if any(not np.array_equal(first, getattr(mk, f.name)) for mk in models[1:]):
            out.append(f.name)
    return out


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
            b, b0 = c.body, c0.body
            if c.sim != c0.sim or (b.n_segments, b.shear) != (b0.n_segments, b0.shear):
                raise ConfigError(
                    "the GPU path needs one structure in all its worlds (sim section,"
                    " body.n_segments, body.shear); allowed: configs that differ in the other"
                    " body parameters and the pneumatics"
                )
        if c0.sim.integrator == "RK4":
            raise ConfigError("sim.integrator = 'RK4'; allowed on the GPU path: Euler, implicit")
        self.wp, self.mjw, self.wg = wp, mjw, wg
        self.device = device or str(wp.get_device())
        self.cfgs, self.n = list(cfgs), len(cfgs)
        # per distinct config: the C twin (its settled state, its damping split) and its model
        self._group, self.refs, models, index = [], [], [], {}
        for c in cfgs:
            key = c.to_toml()
            if key not in index:
                index[key] = len(self.refs)
                ref = TwinPlant(c, plugin=False)
                m = mujoco.MjModel.from_xml_string(build_mjcf(c))
                m.actuator_ctrllimited[:] = 0
                m.dof_damping[:] = ref.model.dof_damping  # the implicit half (TwinPlant's split)
                self.refs.append(ref)
                models.append(m)
            self._group.append(index[key])
        m = self.model = models[0]
        self._nstep, self._dt = c0.steps_per_control, c0.sim.physics_dt_s
        self._act = np.array([m.actuator(f"pressure{i}").id for i in range(N_CHAMBERS)])
        self._plate = m.body("plate").id
        coef = np.zeros((self.n, N_CHAMBERS, m.nq))
        for k, g in enumerate(self._group):
            mk = models[g]
            for i in range(N_CHAMBERS):
                t = mk.tendon(f"chamber{i}").id
                for w in range(mk.tendon_adr[t], mk.tendon_adr[t] + mk.tendon_num[t]):
                    coef[k, i, mk.jnt_qposadr[mk.wrap_objid[w]]] = mk.wrap_prm[w]
        prm, areas = np.zeros((self.n, wg.NPARAM)), np.zeros((self.n, N_CHAMBERS))
        for k, c in enumerate(cfgs):
            g = Gas(c.pneumatics)
            prm[k] = [g.p_atm, g.p_sup, g.c_in, g.c_out, g.b, g.t0, g.n, g.rho_atm, g.rho_sup,
                      g.band, g.delay, c.pneumatics.dead_volume_m3, c.body.length_m, g.c_wall,
                      self._dt]  # fmt: skip
            props = self.refs[self._group[k]].props
            a = getattr(props, "chamber_areas_m2", None)
            areas[k] = a if a is not None else [props.section.chamber_area_m2] * N_CHAMBERS
        self._gas = [Gas(c.pneumatics) for c in cfgs]
        batched = _differing_fields(mjw, models) if len(models) > 1 else []
        damp = np.stack([self.refs[g]._damp_explicit for g in self._group]).astype(np.float32)
        with wp.ScopedDevice(self.device):
            self.mw = mjw.put_model(m, batch_sizes={f: self.n for f in batched})
            for f in batched:  # per-world values of the model fields the configs change
                getattr(self.mw, f).assign(np.stack([getattr(models[g], f) for g in self._group]))
            self.batched_fields = batched
            self.dw = mjw.put_data(m, mujoco.MjData(m), nworld=self.n)
            f64, i32 = wp.float64, wp.int32
            self._prm = wp.array(prm, dtype=f64)
            self._area = wp.array(areas, dtype=f64)
            ten0 = np.stack([self.refs[g]._ten0 for g in self._group])
            self._ten0 = wp.array(ten0, dtype=f64)
            self._coef = wp.array(coef, dtype=f64)
            self._st = wp.zeros((self.n, N_CHAMBERS, 6), dtype=f64)
            self._ist = wp.zeros((self.n, N_CHAMBERS, 6), dtype=i32)
            self._pt = wp.zeros((self.n, N_CHAMBERS, wg.CAP), dtype=f64)
            self._ps = wp.zeros((self.n, N_CHAMBERS, wg.CAP), dtype=i32)
            self._mode = wp.zeros(self.n, dtype=i32)
            self._cmd = wp.zeros((self.n, N_CHAMBERS), dtype=f64)
            self._actw = wp.array(self._act.astype(np.int32), dtype=i32)
            self._damp = wp.array(damp, dtype=wp.float32)
            self._obs = wp.zeros((self.n, N_CHAMBERS), dtype=f64)

    def reset(self, initial: InitialState) -> None:
        """Every world at its C twin's settled state for ``initial`` (cast to float32), the gas
        at the held pressures in the volumes of that state."""
        wp = self.wp
        held = [float(p) for p in initial.held_pressure_pa]
        states = []
        for ref in self.refs:
            ref.reset(initial)
            d = ref.data
            vols = ref.pneumatics.volumes_from_lengths(d.ten_length[ref._ten_ids])
            states.append((d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), vols))
        st = np.zeros((self.n, N_CHAMBERS, 6))
        ist = np.zeros((self.n, N_CHAMBERS, 6), dtype=np.int32)
        for k, g in enumerate(self._gas):
            vols = states[self._group[k]][3]
            for i in range(N_CHAMBERS):
                p = g.p_atm + held[i]
                st[k, i] = [p, p, g.mass(p, vols[i]), vols[i], vols[i], math.nan]
                v = int(ValveState.HOLD) if held[i] > 0 else int(ValveState.EXHAUST)
                ist[k, i] = [v, v, 0, 0, 1, 0]
        with wp.ScopedDevice(self.device):
            for j, name in enumerate(("qpos", "qvel", "ctrl")):
                getattr(self.dw, name).assign(np.stack([states[g][j] for g in self._group]))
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
