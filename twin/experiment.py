"""Deactuation runs: one loop for every controller and every plant (twin or rig).

A run holds one chamber at the actuation pressure, settles, logs ``pre_release_s`` of the held
state, then releases: from then on the controller's signed command u(k) [Pa] is mapped onto the
released chamber (u >= 0) or the opposite one (u < 0) as pressure setpoints. Open loop is the
controller that always commands 0, i.e. both chambers vent (plain exhaust).

Controllers whose ``step`` takes ``u_applied_prev`` (the SMC) are told what the plant really
applied: the signed measured pressure (released minus opposite chamber) of the previous sample,
the input column the default ARX model is fitted on (``twin.identify_twin``). The command is a
setpoint the inner regulator realises during the next period; the measured pressure also carries
clipping at the supply, regulator error and a chamber that cannot vent faster.
"""

from __future__ import annotations

import inspect
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers.base import Controller
from controllers.chamber_map import ChamberMap
from twin.config import ExperimentConfig
from twin.plant import N_CHAMBERS, Command, InitialState, Measurement, Plant, ValveState
from twin.runlog import RunRecord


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


def accepts_applied_input(controller: Controller) -> bool:
    """True when ``controller.step`` takes ``u_applied_prev`` [Pa]."""
    try:
        return "u_applied_prev" in inspect.signature(controller.step).parameters
    except (TypeError, ValueError):
        return False


def signed_pressure(m: Measurement, chamber: int, opposite: bool = True) -> float:
    """The chamber's measured pressure minus the opposite one's [Pa] (the signed input)."""
    p = m.pressure_pa
    value = float(p[chamber])
    if opposite:
        value -= float(p[(chamber + N_CHAMBERS // 2) % N_CHAMBERS])
    return value


class _Recorder:
    def __init__(self, n: int, with_bodies: int) -> None:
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
    poses = getattr(plant, "body_poses", None) if record_bodies else None
    nb = poses()[0].shape[0] if poses else 0
    rec = _Recorder(n_pre + n_post + 1, nb)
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
        feed = spec.feed_applied_pressure and accepts_applied_input(controller)
        p_prev = signed_pressure(m, spec.chamber, spec.opposite_chamber)
        for k in range(n_post + 1):
            theta = m.signed_angle_rad(spec.chamber)
            p_now = signed_pressure(m, spec.chamber, spec.opposite_chamber)
            if k < n_post:
                # the newest realised model input: v(k-1) = p(t_{k-1}), or with an input delay
                # of one period (the command sets the next sample's pressure) v(k) = p(t_k)
                p_feed = p_now if getattr(controller, "input_delay", 0) else p_prev
                if feed and (k > 0 or p_feed is p_now) and math.isfinite(p_feed):
                    u = controller.step(theta, 0.0, u_applied_prev=p_feed)
                else:
                    u = controller.step(theta, 0.0)
                sig = controller.signals()
            else:
                u, sig = 0.0, {}
            rec.add(m, spec.chamber, 0.0, u, sig, poses() if poses else None)
            if k == n_post:
                break
            plant.write(Command.pressures(cmap.pressures(u)))
            plant.advance()
            m = plant.read()
            p_prev = p_now
    except BaseException:
        plant.write(Command.exhaust_all())  # leave the chambers vented whatever went wrong
        raise
    wall = time.perf_counter() - wall0
    n = rec.k
    return RunRecord(
        dt=ts,
        chamber=spec.chamber,
        t_s=rec.t[:n],
        angle_rad=rec.angle[:n],
        direction_rad=rec.direction[:n],
        signed_angle_rad=rec.signed[:n],
        reference_rad=rec.ref[:n],
        command_pa=rec.cmd[:n],
        pressure_pa=rec.p[:n],
        valve_state=rec.v[:n],
        fresh=rec.fresh[:n],
        sample_age_s=rec.age[:n],
        release_index=n_pre,
        controller_signals={k: v[:n] for k, v in rec.signals.items()},
        body_pos=None if rec.pos is None else rec.pos[:n],
        body_quat=None if rec.quat is None else rec.quat[:n],
        events=events,
        meta={"wall_time_s": wall, **(meta or {})},
    )
