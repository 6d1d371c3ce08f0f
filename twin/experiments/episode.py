"""Deactuation runs: one loop for every controller and every plant (twin or rig).

A run holds one chamber at the actuation pressure, settles, logs ``pre_release_s`` of the held
state, then releases: from then on the controller's signed command u(k) [Pa] is mapped onto the
released chamber (u >= 0) or the opposite one (u < 0) as pressure setpoints. Open loop is the
controller that always commands 0, i.e. both chambers vent (plain exhaust).

Controllers that declare ``takes_applied_input`` (the SMC) are told what the plant really
applied: the signed measured pressure (released minus opposite chamber) of the previous sample,
the input column the default ARX model is fitted on (``twin.experiments.identification``).
The command is a setpoint the inner regulator realises during the next period; the measured
pressure also carries clipping at the supply, regulator error and a chamber that cannot vent
faster.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers.base import Controller
from controllers.chamber_map import ChamberMap
from twin.experiments.runlog import RunRecord
from twin.physics.config import ExperimentConfig
from twin.plant import N_CHAMBERS, Command, InitialState, Measurement, Plant, ValveState


@dataclass(frozen=True)
class DeactuationSpec:
    """What to run (SI units)."""

    chamber: int = 0
    actuation_pressure_pa: float = 35e3
    settle_s: float = 1.0
    pre_release_s: float = 0.1
    duration_s: float = 2.0
    opposite_chamber: bool = True  # negative commands inflate the opposite chamber
    feed_applied_pressure: bool = True  # pass the measured pressure as u_applied_prev [-]

    @classmethod
    def from_config(cls, e: ExperimentConfig, opposite_chamber: bool = True) -> DeactuationSpec:
        return cls(
            e.chamber,
            e.actuation_pressure_pa,
            e.settle_s,
            e.pre_release_s,
            e.duration_s,
            opposite_chamber,
        )


def signed_pressure(pressure_pa: Any, chamber: int, opposite: bool = True) -> Any:
    """The signed input [Pa] of the deactuation loop: the released chamber's pressure minus the
    opposite one's (or only the chamber's, ``opposite=False``); per sample for (..., 6) arrays."""
    p = np.asarray(pressure_pa, dtype=float)
    value = p[..., chamber]
    if opposite:
        value = value - p[..., (chamber + N_CHAMBERS // 2) % N_CHAMBERS]
    return float(value) if value.ndim == 0 else value


def controller_step(
    controller: Controller,
    m: Measurement,
    chamber: int,
    opposite: bool,
    p_prev: float | None,
    *,
    feed: bool = True,
) -> float:
    """The controller's command [Pa] for the period after ``m``.

    A controller that takes ``u_applied_prev`` is told the newest realised model input: the
    signed pressure measured at the previous sample, v(k-1) = p(t_{k-1}) (``p_prev``; None on
    the first step), or with an input delay of one period (a setpoint sent now is what the next
    sample measures) the pressure measured now, v(k) = p(t_k).
    """
    theta = m.signed_angle_rad(chamber)
    if feed:
        p = (
            signed_pressure(m.pressure_pa, chamber, opposite)
            if controller.input_delay  # declared by every controller that takes the input
            else p_prev
        )
        if p is not None and math.isfinite(p):
            return controller.step(theta, 0.0, u_applied_prev=p)
    return controller.step(theta, 0.0)


class RunRecorder:
    """Preallocated per-sample arrays of a run; ``record()`` turns what was added into a
    ``RunRecord``. Shared by every loop that drives a plant (deactuation, trajectory, schedules).
    """

    def __init__(self, n: int, with_bodies: int = 0) -> None:
        self.t = np.zeros(n)
        self.angle = np.zeros(n)
        self.direction = np.zeros(n)
        self.signed = np.zeros(n)
        self.ref = np.zeros(n)
        self.cmd = np.zeros(n)
        self.p = np.zeros((n, N_CHAMBERS))
        self.v = np.zeros((n, N_CHAMBERS), dtype=np.int8)
        self.fresh = np.ones(n, dtype=bool)
        self.age = np.zeros(n)
        self.signals: dict[str, np.ndarray] = {}
        self.pos = np.zeros((n, with_bodies, 3)) if with_bodies else None
        self.quat = np.zeros((n, with_bodies, 4)) if with_bodies else None
        self.k = 0

    def add(
        self,
        m: Measurement,
        chamber: int,
        ref: float,
        cmd: float,
        sig: dict[str, float],
        poses: tuple[np.ndarray, np.ndarray] | None,
    ) -> None:
        k = self.k
        self.t[k] = m.t_s
        self.angle[k] = m.angle_rad
        self.direction[k] = m.direction_rad
        self.signed[k] = m.signed_angle_rad(chamber)
        self.ref[k] = ref
        self.cmd[k] = cmd
        self.p[k] = m.pressure_pa
        self.v[k] = m.valve_state
        self.fresh[k] = m.fresh
        self.age[k] = m.sample_age_s
        for name, value in sig.items():
            arr = self.signals.get(name)
            if arr is None:
                arr = self.signals[name] = np.full(self.t.size, np.nan)
            arr[k] = value
        if poses is not None and self.pos is not None and self.quat is not None:
            self.pos[k], self.quat[k] = poses
        self.k += 1

    def record(self, dt: float, chamber: int, release_index: int = 0, **extra: Any) -> RunRecord:
        """The samples added so far; ``extra`` fills the remaining RunRecord fields."""
        n = self.k
        return RunRecord(
            dt=dt,
            chamber=chamber,
            t_s=self.t[:n],
            angle_rad=self.angle[:n],
            direction_rad=self.direction[:n],
            signed_angle_rad=self.signed[:n],
            reference_rad=self.ref[:n],
            command_pa=self.cmd[:n],
            pressure_pa=self.p[:n],
            valve_state=self.v[:n],
            fresh=self.fresh[:n],
            sample_age_s=self.age[:n],
            release_index=release_index,
            controller_signals={k: v[:n] for k, v in self.signals.items()},
            body_pos=None if self.pos is None else self.pos[:n],
            body_quat=None if self.quat is None else self.quat[:n],
            **extra,
        )


def run_deactuation(
    plant: Plant,
    controller: Controller,
    spec: DeactuationSpec,
    *,
    record_bodies: bool = False,
    meta: dict[str, Any] | None = None,
) -> RunRecord:
    """Run one deactuation and return its record (samples at the control period)."""
    ts = plant.control_period_s
    if not math.isclose(controller.dt, ts, rel_tol=1e-9):
        raise ValueError(
            f"controller dt = {controller.dt:g} s differs from the plant's control period"
            f" {ts:g} s; allowed: equal"
        )
    n_pre = round(spec.pre_release_s / ts)
    n_post = max(1, round(spec.duration_s / ts))
    cmap = ChamberMap(spec.chamber, opposite=spec.opposite_chamber)
    poses = plant.body_poses if record_bodies and plant.reports_body_poses else None
    nb = poses()[0].shape[0] if poses else 0
    rec = RunRecorder(n_pre + n_post + 1, nb)
    wall0 = time.perf_counter()
    m = plant.reset(
        InitialState.chamber_held(spec.chamber, spec.actuation_pressure_pa, spec.settle_s)
    )
    hold = [int(ValveState.EXHAUST)] * N_CHAMBERS
    hold[spec.chamber] = int(ValveState.HOLD)
    hold_cmd = Command.valves(hold)
    events: list[tuple[float, str]] = []
    try:
        for _ in range(n_pre):
            rec.add(
                m, spec.chamber, 0.0, spec.actuation_pressure_pa, {}, poses() if poses else None
            )
            plant.write(hold_cmd)
            plant.advance()
            m = plant.read()
        theta0 = m.signed_angle_rad(spec.chamber)
        controller.reset(theta0, spec.actuation_pressure_pa)
        events.append((m.t_s, f"release chamber {spec.chamber} at {math.degrees(theta0):.2f} deg"))
        feed = spec.feed_applied_pressure and controller.takes_applied_input
        p_prev: float | None = None  # no realised input of the released run yet
        for k in range(n_post + 1):
            if k < n_post:
                u = controller_step(controller, m, spec.chamber, spec.opposite_chamber, p_prev,
                                    feed=feed)  # fmt: skip
                sig = controller.signals()
            else:
                u, sig = 0.0, {}
            rec.add(m, spec.chamber, 0.0, u, sig, poses() if poses else None)
            if k == n_post:
                break
            plant.write(Command.pressures(cmap.pressures(u)))
            p_prev = signed_pressure(m.pressure_pa, spec.chamber, spec.opposite_chamber)
            plant.advance()
            m = plant.read()
    except BaseException:
        plant.write(Command.exhaust_all())  # leave the chambers vented whatever went wrong
        raise
    wall = time.perf_counter() - wall0
    return rec.record(ts, spec.chamber, n_pre, events=events,
                      meta={"wall_time_s": wall, **(meta or {})})  # fmt: skip


def impedance_reference(run: RunRecord, m: float, b: float, k_bar: float) -> np.ndarray:
    """The run's angle [rad] up to the release, then the free response of the discrete impedance
    model (eq. 7) started at rest from the release angle: what the SMC should follow."""
    from controllers.impedance import ImpedanceSpec

    k0 = run.release_index
    ref = run.signed_angle_rad.copy()
    imp = ImpedanceSpec(m=m, b=b, k_bar=k_bar).discretize(run.dt)
    ref[k0:] = imp.free_response(float(ref[k0]), len(run) - k0 - 1)
    return ref
