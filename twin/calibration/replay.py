"""Replay a log's inputs through a ``TwinPlant`` built from a config.

``valves`` mode replays the valve states WHEN they were applied. A rig log from a protocol v3
board carries the board's own time of each change (``valves_since_s``, board clock): the new
states act from that instant, inside the period (``TwinPlant.write_at``: the switch lands that
much later plus the valve delay, to the sub-step). A twin's log has an exact clock and its
commands act at the period starts: sample k is read at the start of period k, so the states
logged at sample k + 1 act from sample k's time. A rig log without the board's times
(protocol before v3), or whose board changed the valves more often than it reported, has no
recoverable timing: refused in one line (``timing="period-start"`` assumes the period starts,
the old behaviour). ``pressures`` mode commands the measured gauge pressures of sample k + 1 as
setpoints of the twin's own regulator from sample k's time.

The sensor's latency is applied here, not in the twin: the twin runs with ``latency_s = 0`` and
its angle trace is delayed by a cubic spline. The twin's own latency moves in whole
physics steps (1 ms), which would make the residual a staircase in the latency and its
finite-difference derivative zero or infinite; the spline delay is continuous, its derivative is
exact and it costs no twin run. So that the spline is accurate near the kinks of valve switches,
the twin is read ``SUBSTEPS`` times per log period (the same commands held; the physics is
unchanged). Sensor noise and drops are switched off (the fit predicts the noise-free signal).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from twin.calibration.log import CalibrationError, CalibrationLog
from twin.physics.config import ConfigError, TwinConfig
from twin.plant import CHAMBER_SPACING_RAD, N_CHAMBERS, Command, InitialState

MODES = ("valves", "pressures")
TIMINGS = ("log", "period-start")  # command timing: as recorded (or exact), or assumed
TIME_TOL_S = 1e-6  # board times are whole microseconds
SETTLE_S = 0.5  # settling before sample 0 (the log starts from rest)
SUBSTEPS = (4, 2, 1)  # twin readings per log period, the first the config accepts


@dataclass(frozen=True)
class ReplayInputs:
    """What a worker needs to replay a log (picklable; no file handles)."""

    mode: str
    dt: float  # control period [s]
    chamber: int
    commands: np.ndarray  # (N - 1, 6) valve states or pressure setpoints [Pa gauge]
    held_pa: tuple[float, ...]  # initial gauge pressures of the reset [Pa]
    times: np.ndarray | None = None  # (N,) sample times [s] from 0 (None: k * dt)
    events_t: np.ndarray | None = None  # valves mode: (E,) times the states were applied [s]
    events_v: np.ndarray | None = None  # (E, 6) the valve states applied then

    def sample_times(self) -> np.ndarray:
        n = self.commands.shape[0] + 1
        return np.arange(n) * self.dt if self.times is None else self.times


@dataclass
class ReplayOutput:
    fine_angle_rad: np.ndarray  # (m + 1,) signed angle on the fine grid, no latency [rad]
    pressure_pa: np.ndarray  # (n + 1, 6) chamber gauge pressures at the log's samples [Pa]
    fine_dt: float  # spacing of fine_angle_rad [s]
    substeps: int  # fine steps per control period
    fine_perp_rad: np.ndarray | None = None  # (m + 1,) off-plane bend on the fine grid [rad]

    def angle_at(self, t: np.ndarray, latency_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(angle(t - latency), d angle / d latency) at times ``t`` [s] after sample 0."""
        grid = np.arange(self.fine_angle_rad.size) * self.fine_dt
        return delayed(grid, self.fine_angle_rad, latency_s, t)

    def perp_at(self, t: np.ndarray, latency_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The off-plane bend like :meth:`angle_at`."""
        assert self.fine_perp_rad is not None
        grid = np.arange(self.fine_perp_rad.size) * self.fine_dt
        return delayed(grid, self.fine_perp_rad, latency_s, t)


def replay_inputs(log: CalibrationLog, mode: str = "valves", timing: str = "log") -> ReplayInputs:
    """The inputs of ``log`` in ``mode`` (``valves`` or ``pressures``); ``timing`` ``log``
    (the board's recorded apply times, or a twin log's exact clock) or ``period-start``."""
    if mode not in MODES:
        raise CalibrationError(f"replay mode = {mode!r}; allowed: {', '.join(MODES)}")
    if timing not in TIMINGS:
        raise CalibrationError(f"command timing = {timing!r}; allowed: {', '.join(TIMINGS)}")
    events_t = events_v = None
    if mode == "valves":
        if log.valves is None:
            raise CalibrationError(f"{log.name}: columns valve0..valve5 missing; replay pressures")
        commands = log.valves[1:].astype(np.int8)
        events_t, events_v = valve_events(log, timing)
    else:
        if log.pressure_pa is None:
            raise CalibrationError(f"{log.name}: columns p0_kpa..p5_kpa missing; replay valves")
        p = log.pressure_pa
        bad = ~np.isfinite(p)
        if bad.any():
            k, j = (int(x) for x in np.argwhere(bad)[0])
            raise CalibrationError(
                f"{log.name} line {log.first_data_line + k}, column p{j}_kpa: value is not finite"
            )
        commands = np.clip(p[1:], 0.0, None)
    held = tuple(0.0 for _ in range(N_CHAMBERS))
    if log.pressure_pa is not None and np.all(np.isfinite(log.pressure_pa[0])):
        held = tuple(float(max(v, 0.0)) for v in log.pressure_pa[0])
    uniform = log.clock_is_exact
    return ReplayInputs(
        mode, log.dt, log.chamber, commands, held, None if uniform else log.t, events_t, events_v
    )


def _no_timing(log: CalibrationLog, why: str) -> CalibrationError:
    return CalibrationError(
        f"{log.name}: {why}: when each valve command acted within its period cannot be"
        " recovered (record with a protocol v3 board, or pass --command-timing period-start"
        " to assume the period starts)"
    )


def valve_events(log: CalibrationLog, timing: str = "log") -> tuple[np.ndarray, np.ndarray]:
    """(times [s], (E, 6) states): the valve states of ``log`` as applied, in time order.

    ``log`` timing: a board's recorded apply times (``valves_since_s``) if the log has them,
    else the period starts if the log's clock is exact (a twin's); otherwise, and where the
    board changed the valves more often than the log shows (``valve_changes``), refused.
    """
    assert log.valves is not None
    v = log.valves
    changed = np.flatnonzero(np.any(v[1:] != v[:-1], axis=1)) + 1  # rows with new states
    if timing == "period-start" or (log.valves_since is None and log.clock_is_exact):
        # period k's command (the states at sample k + 1) acts from sample k's time
        t = np.concatenate(([0.0], log.t[changed - 1]))
        return t, np.vstack([v[1:2], v[changed]]).astype(np.int8)
    since = log.valves_since
    if since is None:
        jitter = float(np.max(np.abs(log.t - np.arange(len(log)) * log.dt)))
        raise _no_timing(
            log,
            f"its clock is a board's (off the period grid by up to {jitter * 1e3:.3g} ms) but"
            " the board's apply times are not in it (column valves_since_s)",
        )
    line = log.first_data_line
    bad = changed[~np.isfinite(since[changed])]
    if bad.size:
        raise _no_timing(
            log,
            f"line {line + int(bad[0])}, column valves_since_s: no apply time where the valve"
            " states change (a board before protocol v3)",
        )
    if log.valve_changes is not None and np.all(np.isfinite(log.valve_changes)):
        c = log.valve_changes.astype(np.int64)
        steps = (c[1:] - c[:-1]) % 256
        expect = np.any(v[1:] != v[:-1], axis=1).astype(np.int64)
        lost = np.flatnonzero(steps > expect)
        if lost.size:
            k = int(lost[0]) + 1
            raise _no_timing(
                log,
                f"line {line + k}, column valve_changes: the board changed the valves"
                f" {int(steps[k - 1])} times since the previous sample, the log shows"
                f" {int(expect[k - 1])} (a regulator's or a faster command's states; replay"
                " the pressures instead)",
            )
    t_ev = since[changed]
    # a held row's time is interpolated: one period of slack
    late = np.flatnonzero(t_ev > log.t[changed] + log.dt + TIME_TOL_S)
    if late.size:
        k = int(changed[late[0]])
        raise _no_timing(
            log,
            f"line {line + k}, column valves_since_s: {since[k]:.6f} s is after the sample's"
            f" own time {log.t[k]:.6f} s",
        )
    if np.any(np.diff(t_ev) <= 0):
        k = int(changed[int(np.argmax(np.diff(t_ev) <= 0)) + 1])
        raise _no_timing(log, f"line {line + k}, column valves_since_s: apply times not increasing")
    return np.concatenate(([0.0], t_ev)), np.vstack([v[0:1], v[changed]]).astype(np.int8)


def fine_commands(times: np.ndarray, n_fine: int, fine_dt: float) -> np.ndarray:
    """Index of the log period whose command acts during each of ``n_fine`` fine steps.

    Period k's command acts from sample k's time to sample k + 1's (on a rig the samples' board
    times, which jitter and drift from k * dt when the host loop overruns); a fine step takes
    the command of the period its midpoint falls in."""
    mid = (np.arange(n_fine) + 0.5) * fine_dt
    k = np.searchsorted(times, mid, side="right") - 1
    return np.clip(k, 0, times.size - 2)


def replay_config(cfg: TwinConfig, dt: float) -> TwinConfig:
    """``cfg`` read ``SUBSTEPS`` times per log period ``dt`` [s]; no latency, noise or drops."""
    sensor = dataclasses.replace(cfg.sensor, latency_s=0.0, noise_std_rad=0.0)
    sensor = dataclasses.replace(sensor, drop_probability=0.0)
    err = None
    for m in SUBSTEPS:
        try:
            sim = dataclasses.replace(cfg.sim, control_period_s=float(dt) / m)
            return dataclasses.replace(cfg, sensor=sensor, sim=sim)
        except ConfigError as exc:
            err = exc
    raise CalibrationError(f"the log's control period {dt:g} s: {err}") from None


def replay(cfg: TwinConfig, inputs: ReplayInputs, n_periods: int | None = None) -> ReplayOutput:
    """Run ``n_periods`` log periods (default: all) of ``inputs`` on a new ``TwinPlant(cfg)``.

    ``cfg`` must already be a :func:`replay_config`. The twin runs on a fine grid of
    ``SUBSTEPS`` steps per period until sample ``n_periods``'s time; valve states act from
    their event times (within a step by ``TwinPlant.write_at``), pressure setpoints per step
    by :func:`fine_commands`; pressures are interpolated at the samples' times.
    """
    from twin.physics.twin_plant import TwinPlant

    n = inputs.commands.shape[0] if n_periods is None else int(n_periods)
    sub = round(inputs.dt / cfg.sim.control_period_s)
    fine_dt = inputs.dt / sub
    times = inputs.sample_times()
    n_fine = max(1, int(np.ceil(times[n] / fine_dt - 1e-6)))
    which = fine_commands(times[: n + 2] if n + 2 <= times.size else times, n_fine, fine_dt)
    plant = TwinPlant(cfg)
    sup = cfg.pneumatics.supply_pressure_pa
    held = tuple(min(p, sup) for p in inputs.held_pa)
    angle = np.empty(n_fine + 1)
    perp = np.empty(n_fine + 1)
    away = inputs.chamber * CHAMBER_SPACING_RAD + np.pi
    fine_p = np.empty((n_fine + 1, N_CHAMBERS))
    try:
        m = plant.reset(InitialState(held, SETTLE_S))
        ch = inputs.chamber
        angle[0], fine_p[0] = m.signed_angle_rad(ch), m.pressure_pa
        perp[0] = m.angle_rad * np.sin(m.direction_rad - away)
        ev_t, ev_v = inputs.events_t, inputs.events_v
        if ev_t is not None:  # valves mode: each state from its apply time, inside the step
            assert ev_v is not None
            ev_j = np.maximum(np.floor(ev_t / fine_dt + 1e-9).astype(np.int64), 0)
            ev_off = np.clip(ev_t - ev_j * fine_dt, 0.0, fine_dt * (1 - 1e-9))
            e, n_ev = 0, ev_t.size
        for j in range(n_fine):
            if ev_t is None:
                plant.write(Command.pressures(inputs.commands[which[j]]))
            else:
                while e < n_ev and ev_j[e] <= j:
                    plant.write_at(Command.valves(ev_v[e]), float(ev_off[e]))
                    e += 1
            plant.advance()
            m = plant.read()
            angle[j + 1], fine_p[j + 1] = m.signed_angle_rad(ch), m.pressure_pa
            perp[j + 1] = m.angle_rad * np.sin(m.direction_rad - away)
    finally:
        plant.close()
    grid = np.arange(n_fine + 1) * fine_dt
    tq = times[: n + 1]
    pressure = np.column_stack([np.interp(tq, grid, fine_p[:, c]) for c in range(N_CHAMBERS)])
    return ReplayOutput(angle, pressure, fine_dt, sub, perp)


def delayed(
    grid: np.ndarray, y: np.ndarray, latency_s: float, t: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(y(t - latency), dy/dlatency) by a cubic spline through (grid, y), y held before grid[0];
    ``t`` defaults to ``grid``."""
    t = grid if t is None else t
    spline = CubicSpline(grid, y)
    tq = t - latency_s
    before = tq < grid[0]
    tq = np.where(before, grid[0], tq)
    return spline(tq), np.where(before, 0.0, -spline(tq, 1))
