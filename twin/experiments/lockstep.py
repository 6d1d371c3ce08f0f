"""Deactuation runs of many twins in lockstep on a ``BatchTwin``: ``run_deactuation``'s episode
(the hold, the release, the controller period by period), one lane per (config, controller).

The per-lane logic is ``twin.experiments.episode``'s (``controller_step``, ``RunRecorder``,
``ChamberMap``, ``signed_pressure``), period by period for every lane before the batch advances
them together; each lane's record and true angle equal those of ``run_deactuation`` on
``TwinPlant(cfg)`` with a ``robustness.TrueAngleRecorder`` (``tests/test_twin_batch.py``). The
controllers stay scalar objects, one per lane (a controller is the N = 1 case); only the physics
is batched.

``run_job_chunk`` is a study's worker on this path (``robustness.run_draw_chunk``): a chunk of
jobs (draws), every controller of every job a lane of one batch.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from controllers.base import Controller
from controllers.chamber_map import ChamberMap
from twin.experiments.episode import DeactuationSpec, controller_step
from twin.experiments.runlog import RunRecord
from twin.physics.batch import BatchTwin
from twin.physics.config import TwinConfig
from twin.plant import CHAMBER_SPACING_RAD, N_CHAMBERS, Command, InitialState, ValveState


class _Prototypes:
    """A ``ControllerDesign`` that builds each (kind, params) controller once and hands out
    copies (a controller's design, e.g. the tracking SMC's margins, costs milliseconds; a fresh
    copy of the unused prototype is that controller, ``reset`` before use)."""

    def __init__(self, design) -> None:
        self.design = design
        self._made: dict[str, Any] = {}

    def controller(self, kind: str, params: dict[str, Any], **kw: Any) -> Controller:
        key = repr((kind, sorted(params.items()), sorted(kw.items())))
        if key not in self._made:
            self._made[key] = self.design.controller(kind, params, **kw)
        return copy.deepcopy(self._made[key])

    def __getattr__(self, name: str) -> Any:
        return getattr(self.design, name)


class _Sample:
    """What ``controller_step`` reads of a measurement: the signed angle and the pressures."""

    __slots__ = ("pressure_pa", "theta")

    def __init__(self, theta: float, pressure_pa: np.ndarray) -> None:
        self.theta, self.pressure_pa = theta, pressure_pa

    def signed_angle_rad(self, chamber: int) -> float:
        return self.theta


def run_deactuations(
    cfgs: Sequence[TwinConfig],
    controllers: Sequence[Controller],
    spec: DeactuationSpec,
    nthread: int = 1,
    record_signals: bool = True,
) -> list[tuple[RunRecord, np.ndarray]]:
    """(record, true signed angle [rad] per sample) of the deactuation of each lane i: twin
    ``cfgs[i]`` under ``controllers[i]``; lanes with equal configs settle once. The samples of
    all lanes are recorded together, per period, in (lanes, samples) arrays; the controllers
    run one by one. ``record_signals=False`` leaves the controllers' signals out."""
    n = len(cfgs)
    if len(controllers) != n:
        raise ValueError(f"{len(controllers)} controllers for {n} twins; allowed: equal")
    bt = BatchTwin(cfgs, nthread)
    ts = bt.control_period_s
    for ctrl in controllers:
        if not math.isclose(ctrl.dt, ts, rel_tol=1e-9):
            raise ValueError(
                f"controller dt = {ctrl.dt:g} s differs from the plant's control period"
                f" {ts:g} s; allowed: equal"
            )
    c, opposite = spec.chamber, spec.opposite_chamber
    opp = (c + N_CHAMBERS // 2) % N_CHAMBERS
    away = c * CHAMBER_SPACING_RAD + math.pi
    hold = [int(ValveState.EXHAUST)] * N_CHAMBERS
    hold[c] = int(ValveState.HOLD)
    hold_cmds = [Command.valves(hold)] * n
    n_pre, n_ctl = round(spec.pre_release_s / ts), max(1, round(spec.duration_s / ts))
    total = n_pre + n_ctl + 1
    rec = _Records(n, total)
    true = np.empty((n, total))
    lanes_c = [c] * n
    wall0 = time.perf_counter()
    ms = bt.reset(InitialState.chamber_held(c, spec.actuation_pressure_pa, spec.settle_s))
    true[:, 0] = bt.true_signed_angles(lanes_c)
    rec.add_measurements(0, ms, c)
    for k in range(n_pre):
        rec.cmd[:, k] = spec.actuation_pressure_pa
        bt.write(hold_cmds)
        bt.advance_raw()
        true[:, k + 1] = bt.true_signed_angles(lanes_c)
        rec.add_sensor(k + 1, bt, away)
    events, feed = [], []
    for i, ctrl in enumerate(controllers):
        theta0 = float(rec.signed[i, n_pre])
        ctrl.reset(theta0, spec.actuation_pressure_pa)
        t0 = float(rec.t[i, n_pre])
        events.append([(t0, f"release chamber {c} at {math.degrees(theta0):.2f} deg")])
        feed.append(spec.feed_applied_pressure and ctrl.takes_applied_input)
    p_prev: list[float | None] = [None] * n
    signals: list[dict[str, np.ndarray]] = [{} for _ in range(n)]
    sp = np.zeros((n, N_CHAMBERS))
    for k in range(n_pre, n_pre + n_ctl):
        p = rec.p[:, k]
        signed_now = (p[:, c] - p[:, opp] if opposite else p[:, c]).tolist()
        thetas = rec.signed[:, k].tolist()
        u = rec.cmd[:, k]
        for i, ctrl in enumerate(controllers):
            m = _Sample(thetas[i], p[i])
            u[i] = controller_step(ctrl, m, c, opposite, p_prev[i], feed=feed[i])
            if record_signals:
                _add_signals(signals[i], ctrl.signals(), k, total)
            p_prev[i] = signed_now[i]
        if not np.isfinite(u).all():
            i = int(np.flatnonzero(~np.isfinite(u))[0])
            ChamberMap(c, opposite=opposite).pressures(u[i])  # its one-line error
        sp[:] = 0.0
        pos = u >= 0.0
        sp[pos, c] = u[pos]
        if opposite:
            sp[~pos, opp] = -u[~pos]
        bt.write_pressures(sp)
        bt.advance_raw()
        true[:, k + 1] = bt.true_signed_angles(lanes_c)
        rec.add_sensor(k + 1, bt, away)
    wall = (time.perf_counter() - wall0) / n
    return [
        (
            rec.record(i, ts, c, n_pre, signals[i], events=events[i], meta={"wall_time_s": wall}),
            true[i],
        )
        for i in range(n)
    ]


def _add_signals(store: dict[str, np.ndarray], sig: dict[str, float], k: int, n: int) -> None:
    for name, value in sig.items():
        arr = store.get(name)
        if arr is None:
            arr = store[name] = np.full(n, np.nan)
        arr[k] = value


class _Records:
    """``RunRecorder``'s arrays for all lanes, (lanes, samples); ``record(i)`` is lane i's."""

    def __init__(self, n: int, total: int) -> None:
        self.t = np.zeros((n, total))
        self.angle = np.zeros((n, total))
        self.direction = np.zeros((n, total))
        self.signed = np.zeros((n, total))
        self.cmd = np.zeros((n, total))
        self.p = np.zeros((n, total, N_CHAMBERS))
        self.v = np.zeros((n, total, N_CHAMBERS), dtype=np.int8)
        self.fresh = np.ones((n, total), dtype=bool)
        self.age = np.zeros((n, total))

    def add_measurements(self, k: int, ms, chamber: int) -> None:
        for i, m in enumerate(ms):
            self.t[i, k] = m.t_s
            self.angle[i, k] = m.angle_rad
            self.direction[i, k] = m.direction_rad
            self.signed[i, k] = m.signed_angle_rad(chamber)
            self.p[i, k] = m.pressure_pa
            self.v[i, k] = m.valve_state
            self.fresh[i, k] = m.fresh
            self.age[i, k] = m.sample_age_s

    def add_sensor(self, k: int, bt: BatchTwin, away: float) -> None:
        """Sample k of every lane from the batch's sensor outputs, through each lane's link."""
        t, angle, direction, fresh, age = bt.link_samples()
        self.t[:, k] = t
        self.angle[:, k] = angle
        self.direction[:, k] = direction
        self.fresh[:, k] = fresh
        self.age[:, k] = age
        cos = math.cos
        self.signed[:, k] = [a * cos(d - away) for a, d in zip(angle, direction, strict=True)]
        self.p[:, k] = bt.pressures()
        self.v[:, k] = bt.valves()

    def record(self, i: int, dt: float, chamber: int, release: int, signals, **extra):
        return RunRecord(
            dt=dt,
            chamber=chamber,
            t_s=self.t[i],
            angle_rad=self.angle[i],
            direction_rad=self.direction[i],
            signed_angle_rad=self.signed[i],
            reference_rad=np.zeros(self.t.shape[1]),
            command_pa=self.cmd[i],
            pressure_pa=self.p[i],
            valve_state=self.v[i],
            fresh=self.fresh[i],
            sample_age_s=self.age[i],
            release_index=release,
            controller_signals=signals,
            body_pos=None,
            body_quat=None,
            **extra,
        )


def run_job_chunk(lanes, result, jobs: Sequence[Any]) -> list[Any]:
    """Study jobs in lockstep: ``lanes(job, design) -> (cfg, extra, controllers)`` of each job
    (``robustness.draw_lanes``), all their controllers as the lanes of one batch, then
    ``result(job, extra, [(record, true angle) per controller])`` (``robustness.draw_result``),
    in the order of ``jobs``: the results of running each job alone."""
    from twin.experiments.design import ControllerDesign

    cfgs, ctrls, extras, sizes = [], [], [], []
    spec = None
    designs: dict[tuple[int, int], _Prototypes] = {}
    for job in jobs:
        key = id(job.design_cfg), id(job.model)
        if key not in designs:
            designs[key] = _Prototypes(ControllerDesign(job.design_cfg, model=job.model))
        cfg, extra, lane_ctrls = lanes(job, designs[key])
        lane_spec = DeactuationSpec.from_config(cfg.experiment)
        if spec is not None and lane_spec != spec:
            raise ValueError("jobs with different experiments in one batch; allowed: one")
        spec = lane_spec
        cfgs += [cfg] * len(lane_ctrls)
        ctrls += lane_ctrls
        extras.append(extra)
        sizes.append(len(lane_ctrls))
    if spec is None:
        return []
    runs = run_deactuations(cfgs, ctrls, spec, record_signals=False)
    out, at = [], 0
    for job, extra, n in zip(jobs, extras, sizes, strict=True):
        out.append(result(job, extra, runs[at : at + n]))
        at += n
    return out
