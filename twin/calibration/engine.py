"""``calibrate``: log -> replay -> fit -> identifiability -> result; ``twin calibrate`` wraps it."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from twin.calibration.fit import Objective, Progress, Replayer, fit
from twin.calibration.identifiability import analyse
from twin.calibration.log import CalibrationError, CalibrationLog, load_log
from twin.calibration.parameters import LATENCY_KEY, make_specs, parse_keys, with_latency
from twin.calibration.replay import replay_inputs
from twin.calibration.result import CalibrationResult, fit_percent
from twin.physics.config import TwinConfig


def calibrate(
    log: CalibrationLog | str | Path,
    base: TwinConfig | None = None,
    params: str | list[str] | None = None,
    *,
    mode: str = "valves",
    timing: str = "log",
    n_starts: int = 3,
    seed: int = 0,
    workers: int = 2,
    fit_fraction: float = 0.7,
    use_pressure: bool = True,
    max_nfev: int = 30,
    solver: str = "scipy",
    progress: Progress | None = None,
) -> CalibrationResult:
    """Fit ``params`` (``"section.key,..."``; default ``parameters.DEFAULT_KEYS``) of ``base``
    so that the twin's angle, replaying the log's inputs (``mode`` ``valves`` or ``pressures``),
    matches the log on its first ``fit_fraction`` of the cycles; validate on the rest.
    ``timing``: ``log`` replays the valve states when the log says they were applied (the
    board's clock; a twin log's period starts) and refuses a log that cannot say;
    ``period-start`` assumes each command acted at the start of its period.

    ``n_starts`` local solves (the first from ``base``, the others drawn for ``seed``) of at most
    ``max_nfev`` residual evaluations each; Jacobian columns on ``workers`` processes;
    ``use_pressure`` adds the driven chambers' pressures to the residual (valves mode).
    ``progress`` receives one-line messages. Raises :class:`CalibrationError`.
    """
    if not isinstance(log, CalibrationLog):
        log = load_log(log)
    if not 0.1 <= fit_fraction <= 0.9:
        raise CalibrationError(f"fit fraction = {fit_fraction!r}; allowed: 0.1 to 0.9")
    base = base or TwinConfig()
    keys = parse_keys(params, mode)
    specs = make_specs(base, keys, log.dt)
    inputs = replay_inputs(log, mode, timing)
    split = log.split_index(fit_fraction)
    say = progress or (lambda _msg: None)
    say(
        f"{log.name}: {len(log)} samples at {log.dt:g} s, {log.cycle_starts.size} cycles;"
        f" fit on samples 0..{split - 1}, validate on {split}..{len(log) - 1};"
        f" {len(specs)} parameters, {n_starts} start(s), {workers} worker(s)"
        + (f"; {log.n_stale} stale sample(s) left out" if log.n_stale else "")
    )
    t0 = time.perf_counter()
    with Replayer(log, inputs, base, workers) as rp:
        objective = Objective(rp, specs, split, use_pressure)
        fr = fit(objective, n_starts, seed, max_nfev, progress, solver)
        ident = analyse(specs, fr.z, fr.residual, fr.jacobian, fr.channels, fr.channel_names)
        for w in ident.warnings:
            say(f"warning: {w}")
        initial = {s.key: s.initial for s in specs}
        twin_values = {k: v for k, v in fr.values.items() if k != LATENCY_KEY}
        twin_initial = {k: v for k, v in initial.items() if k != LATENCY_KEY}
        n_all = inputs.commands.shape[0]
        cal, nom = rp.run_many([twin_values, twin_initial], n_all)
        counters = dataclasses.asdict(rp.counters)
    counters["seconds"] = time.perf_counter() - t0
    lat_fit = fr.values.get(LATENCY_KEY, base.sensor.latency_s)
    y_cal = cal.angle_at(log.angle_t, lat_fit)[0]
    y_nom = nom.angle_at(log.angle_t, base.sensor.latency_s)[0]
    y = log.angle_rad
    k = np.arange(len(log))
    val, est = log.valid & (k >= split), log.valid & (k < split)  # stale samples left out
    cfg = objective.rp.config(twin_values)
    # the sensor's noise and drops were off for the replay only
    bs = base.sensor
    sensor = dataclasses.replace(
        cfg.sensor, noise_std_rad=bs.noise_std_rad, drop_probability=bs.drop_probability
    )
    sim = dataclasses.replace(cfg.sim, control_period_s=log.dt)  # the replay read it finer
    cfg = dataclasses.replace(cfg, sensor=sensor, sim=sim, name=f"{base.name}-calibrated")
    cfg, lat_written = with_latency(cfg, lat_fit)
    say(
        f"validation free-run fit {fit_percent(y[val], y_cal[val]):.1f} % (nominal"
        f" {fit_percent(y[val], y_nom[val]):.1f} %); {counters['twin_runs']} twin runs,"
        f" {counters['seconds']:.1f} s"
    )
    return CalibrationResult(
        config=cfg,
        initial_config=base,
        values=dict(fr.values),
        initial=initial,
        identifiability=ident,
        fit_free_run_val_pct=fit_percent(y[val], y_cal[val]),
        fit_nominal_val_pct=fit_percent(y[val], y_nom[val]),
        fit_free_run_est_pct=fit_percent(y[est], y_cal[est]),
        split_index=split,
        t=log.t,
        measured_rad=y,
        calibrated_rad=np.asarray(y_cal),
        nominal_rad=np.asarray(y_nom),
        counters=counters,
        mode=mode,
        log_name=log.name,
        latency_written_s=lat_written if LATENCY_KEY in fr.values else None,
        starts=fr.starts,
    )
