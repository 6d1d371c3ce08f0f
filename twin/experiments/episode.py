"""The episode loop: one loop for every experiment, every controller and every plant.

``run_episode`` resets a plant and plays segments one after the other: ``Commands`` (a hold, a
ramp, an excitation schedule) and ``Controlled`` (a release under a controller), recording every
control period in a ``RunRecorder``. The deactuation run (below), the trajectory
(``twin.experiments.trajectory``), schedule playback (``twin.experiments.identification``), the
compare and sweep jobs and the ZN experiment are all this loop.

A deactuation holds one chamber at the actuation pressure, settles, logs ``pre_release_s`` of the
held state, then releases: from then on the controller's signed command u(k) [Pa] is mapped onto the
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
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers.base import Controller
from controllers.chamber_map import ChamberMap
from twin.experiments.runlog import TIMING_COLUMNS, RunRecord
from twin.physics.config import ConfigError, ExperimentConfig
from twin.plant import (
    N_CHAMBERS,
    BoardController,
    Command,
    InitialState,
    Measurement,
    Plant,
    ValveState,
)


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
        self.timing: dict[str, np.ndarray] = {}  # a v3 board's valve apply times, if reported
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
        for name in TIMING_COLUMNS:
            if m.extras and name in m.extras:
                arr = self.timing.get(name)
                if arr is None:
                    arr = self.timing[name] = np.full(self.t.size, np.nan)
                arr[k] = m.extras[name]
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
            **{name: a[:n] for name, a in self.timing.items()},
            **extra,
        )


@dataclass(frozen=True)
class Commands:
    """``n`` periods of commands that do not depend on the measurement (a schedule, a hold, a
    ramp): ``command(k)`` gives the k-th Command and the value [Pa] recorded as the command."""

    n: int
    chamber: int  # bending plane of the recorded signed angle
    command: Callable[[int], tuple[Command, float]]


@dataclass(frozen=True)
class Controlled:
    """``n`` periods under ``controller`` acting in ``chamber``'s bending plane (a release).

    Its signed command u [Pa] goes to the chamber (u >= 0) or the opposite one (u < 0,
    ``opposite``) as pressure setpoints. At the start the controller is reset at the measured
    angle under ``u0_pa`` (None: the chamber's measured pressure).
    """

    n: int
    chamber: int
    controller: Controller
    opposite: bool = True
    u0_pa: float | None = None
    feed_applied_pressure: bool = True  # only for controllers that declare takes_applied_input
    record_signals: bool = True


@dataclass(frozen=True)
class OnBoard:
    """``n`` periods of a release under the controller on the plant's own board (``board``,
    from ``plant.controller_on_board``, the rig's protocol v2): each period the board's command
    at the sample is recorded and the next reference sent; the loop writes no command."""

    n: int
    chamber: int
    board: BoardController
    u0_pa: float | None = None


Segment = Commands | Controlled | OnBoard


@dataclass
class Episode:
    """What ``run_episode`` returns: the recorder, each segment's first sample, the events."""

    recorder: RunRecorder
    starts: list[int]
    events: list[tuple[float, str]]


def run_episode(
    plant: Plant, initial: InitialState, segments: list[Segment], *, record_bodies: bool = False
) -> Episode:
    """The one loop: reset ``plant`` to ``initial``, play ``segments`` one after the other,
    record every control period and one last sample; vent all chambers if anything fails.

    Sample k is measured at the start of period k, before that period's command acts.
    """
    if not segments:
        raise ValueError("segments = []; allowed: at least one segment")
    for seg in segments:
        dt = seg.controller.dt if isinstance(seg, Controlled) else None
        dt = seg.board.dt if isinstance(seg, OnBoard) else dt
        if dt is not None and not math.isclose(dt, plant.control_period_s, rel_tol=1e-9):
            raise ConfigError(  # the controller's dt is the config's sim.control_period_s
                f"controller dt = {dt:g} s differs from the plant's control period"
                f" {plant.control_period_s:g} s; allowed: equal (sim.control_period_s)"
            )
    poses = plant.body_poses if record_bodies and plant.reports_body_poses else None
    rec = RunRecorder(sum(s.n for s in segments) + 1, poses()[0].shape[0] if poses else 0)
    ep = Episode(rec, [], [])
    m = plant.reset(initial)
    try:
        for seg in segments:
            ep.starts.append(rec.k)
            if isinstance(seg, Commands):
                for k in range(seg.n):
                    command, u = seg.command(k)
                    rec.add(m, seg.chamber, 0.0, u, {}, poses() if poses else None)
                    plant.write(command)
                    plant.advance()
                    m = plant.read()
                continue
            if isinstance(seg, OnBoard):
                m = _play_on_board(plant, seg, m, rec, ep, poses)
                continue
            ctrl, c = seg.controller, seg.chamber
            cmap = ChamberMap(c, opposite=seg.opposite)
            theta0 = m.signed_angle_rad(c)
            ctrl.reset(theta0, float(m.pressure_pa[c]) if seg.u0_pa is None else seg.u0_pa)
            ep.events.append((m.t_s, f"release chamber {c} at {math.degrees(theta0):.2f} deg"))
            feed = seg.feed_applied_pressure and ctrl.takes_applied_input
            p_prev: float | None = None  # no realised input of this release yet
            for _ in range(seg.n):
                u = controller_step(ctrl, m, c, seg.opposite, p_prev, feed=feed)
                sig = ctrl.signals() if seg.record_signals else {}
                rec.add(m, c, 0.0, u, sig, poses() if poses else None)
                plant.write(Command.pressures(cmap.pressures(u)))
                p_prev = signed_pressure(m.pressure_pa, c, seg.opposite)
                plant.advance()
                m = plant.read()
        rec.add(m, segments[-1].chamber, 0.0, 0.0, {}, poses() if poses else None)
    except BaseException:
        plant.write(Command.exhaust_all())  # leave the chambers vented whatever went wrong
        raise
    return ep


def _play_on_board(
    plant: Plant,
    seg: OnBoard,
    m: Measurement,
    rec: RunRecorder,
    ep: Episode,
    poses: Callable[[], tuple[np.ndarray, np.ndarray]] | None,
) -> Measurement:
    """The ``OnBoard`` segment of ``run_episode``; returns the measurement after it."""
    board, c = seg.board, seg.chamber
    theta0 = m.signed_angle_rad(c)
    board.start(theta0, float(m.pressure_pa[c]) if seg.u0_pa is None else seg.u0_pa, 0.0)
    ep.events.append((m.t_s, f"release chamber {c} at {math.degrees(theta0):.2f} deg"))
    try:
        for _ in range(seg.n):
            u = board.command(m)
            rec.add(m, c, 0.0, u, board.signals(), poses() if poses else None)
            board.send_reference(0.0)
            plant.advance()
            m = plant.read()
    finally:
        board.stop()
    return m


def run_deactuation(
    plant: Plant,
    controller: Controller,
    spec: DeactuationSpec,
    *,
    board: BoardController | None = None,
    record_bodies: bool = False,
    meta: dict[str, Any] | None = None,
) -> RunRecord:
    """Run one deactuation and return its record (samples at the control period).

    ``board``: the release runs under this controller on the plant's board (made from
    ``controller`` by ``plant.controller_on_board``) instead of ``controller`` on the host."""
    ts = plant.control_period_s
    hold = [int(ValveState.EXHAUST)] * N_CHAMBERS
    hold[spec.chamber] = int(ValveState.HOLD)
    hold_cmd = Command.valves(hold)
    segments: list[Segment] = [
        Commands(
            round(spec.pre_release_s / ts),
            spec.chamber,
            lambda _k: (hold_cmd, spec.actuation_pressure_pa),
        ),
        Controlled(
            max(1, round(spec.duration_s / ts)),
            spec.chamber,
            controller,
            opposite=spec.opposite_chamber,
            u0_pa=spec.actuation_pressure_pa,
            feed_applied_pressure=spec.feed_applied_pressure,
        )
        if board is None
        else OnBoard(
            max(1, round(spec.duration_s / ts)), spec.chamber, board, spec.actuation_pressure_pa
        ),
    ]
    wall0 = time.perf_counter()
    initial = InitialState.chamber_held(spec.chamber, spec.actuation_pressure_pa, spec.settle_s)
    ep = run_episode(plant, initial, segments, record_bodies=record_bodies)
    wall = time.perf_counter() - wall0
    return ep.recorder.record(ts, spec.chamber, ep.starts[1], events=ep.events,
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
