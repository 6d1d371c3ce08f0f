"""``calibrate``: log -> replay -> fit -> identifiability -> result; ``twin calibrate`` wraps it."""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

from twin.calibration.fit import MultiObjective, Objective, Progress, Replayer, fit, make_pool
from twin.calibration.identifiability import analyse, set_intervals
from twin.calibration.log import CalibrationError, CalibrationLog, load_log
from twin.calibration.parameters import (
    LATENCY_KEY,
    make_specs,
    parse_keys,
    std_scale,
    with_latency,
)
from twin.calibration.replay import replay_inputs
from twin.calibration.result import CalibrationResult, fit_percent
from twin.calibration.structure import consider_shifts, residual_whiteness, structure_advice
from twin.experiments.cluster import ray_session
from twin.physics.config import ConfigError, TwinConfig
from twin.physics.consider import ConsiderPriors


def calibrate(
    log: CalibrationLog | str | Path | list[CalibrationLog | str | Path],
    base: TwinConfig | None = None,
    params: str | list[str] | None = None,
    *,
    mode: str = "valves",
    timing: str = "log",
    n_starts: int = 0,
    seed: int = 0,
    workers: int = 2,
    fit_fraction: float = 0.7,
    use_pressure: bool = True,
    max_nfev: int = 30,
    solver: str = "scipy",
    consider: bool = True,
    consider_priors: ConsiderPriors | None = None,
    progress: Progress | None = None,
    cluster: str | None = None,
) -> CalibrationResult:
    """Fit ``params`` (``"section.key,..."``; default ``parameters.DEFAULT_KEYS``) of ``base``
    so that the twin's angle, replaying the log's inputs (``mode`` ``valves`` or ``pressures``),
    matches the log on its first ``fit_fraction`` of the cycles; validate on the rest.
    ``timing``: ``log`` replays the valve states when the log says they were applied (the
    board's clock; a twin log's period starts) and refuses a log that cannot say;
    ``period-start`` assumes each command acted at the start of its period.

    ``n_starts`` local solves (the first from ``base``, the others drawn for ``seed``; 0: auto,
    more than one only when the first fits poorly or ends on a bound) of at most
    ``max_nfev`` residual evaluations each; Jacobian columns on ``workers`` processes;
    ``use_pressure`` adds the driven chambers' pressures to the residual (valves mode).
    ``consider``: the intervals include the structure the twin leaves out (``structure``: one
    twin run per considered quantity), with the prior sizes ``consider_priors`` (default
    ``ConsiderPriors()``). ``progress`` receives one-line messages. Raises
    :class:`CalibrationError`.
    """
    logs = [x if isinstance(x, CalibrationLog) else load_log(x) for x in _as_list(log)]
    log = logs[0]
    if not 0.1 <= fit_fraction <= 0.9:
        raise CalibrationError(f"fit fraction = {fit_fraction!r}; allowed: 0.1 to 0.9")
    if any(abs(x.dt - log.dt) > 1e-12 for x in logs):
        raise CalibrationError(
            f"control periods {', '.join(f'{x.dt:g}' for x in logs)} s differ; allowed: one"
        )
    base = base or TwinConfig()
    keys = parse_keys(params, mode)
    specs = make_specs(base, keys, log.dt)
    per_chamber = any("[" in k for k in keys)  # the off-plane bend tells the chambers apart
    inputs = [replay_inputs(x, mode, timing) for x in logs]
    splits = [x.split_index(fit_fraction) for x in logs]
    say = progress or (lambda _msg: None)
    for x, sp in zip(logs, splits, strict=True):
        say(
            f"{x.name}: {len(x)} samples at {x.dt:g} s, chamber {x.chamber},"
            f" {x.cycle_starts.size} cycles; fit on samples 0..{sp - 1}, validate on"
            f" {sp}..{len(x) - 1}"
            + (f"; {x.n_stale} stale sample(s) left out" if x.n_stale else "")
        )
    where = f"the Ray cluster {cluster}" if cluster else f"{workers} worker(s)"
    say(f"{len(specs)} parameters, {n_starts} start(s), {where}")
    with ray_session(cluster):
        return _calibrate(logs, inputs, splits, base, specs, n_starts, seed, workers,
                          use_pressure, per_chamber, max_nfev, solver, consider,
                          consider_priors, progress, mode, cluster)  # fmt: skip


def _calibrate(logs, inputs, splits, base, specs, n_starts, seed, workers, use_pressure,
               per_chamber, max_nfev, solver, consider, consider_priors, progress, mode,
               cluster) -> CalibrationResult:  # fmt: skip
    say = progress or (lambda _msg: None)
    log, split = logs[0], splits[0]
    t0 = time.perf_counter()
    pool = None if cluster else make_pool(inputs, max(1, int(workers)))
    rps = [
        Replayer(x, inp, base, workers, pool=pool, index=i, cluster=cluster)
        for i, (x, inp) in enumerate(zip(logs, inputs, strict=True))
    ]
    for r in rps[1:]:
        r.counters = rps[0].counters
    rp = rps[0]
    try:
        parts = [
            Objective(r, specs, sp, use_pressure, per_chamber)
            for r, sp in zip(rps, splits, strict=True)
        ]
        objective: Objective | MultiObjective = (
            parts[0] if len(parts) == 1 else MultiObjective(parts)
        )
        fr = fit(objective, n_starts, seed, max_nfev, progress, solver)
        scales = [std_scale(sp, consider_priors) for sp in specs]
        ident = analyse(
            specs, fr.z, fr.residual, fr.jacobian, fr.channels, fr.channel_names, fr.blocks,
            scales,
        )  # fmt: skip
        twin_fit = {k: v for k, v in fr.values.items() if k != LATENCY_KEY}
        if consider and ident.covariance_robust_z is not None:
            # what the twin's structure leaves out, as a consider covariance (structure.py)
            priors = consider_priors or ConsiderPriors()
            shifts = consider_shifts(objective, fr, twin_fit, priors)
            ident.consider_priors = priors.to_dict()
            p0 = np.zeros((len(specs), len(specs)))  # every prior 0: no consider term
            cov_s = sum((np.outer(d, d) for d in shifts.values()), p0)
            dvdz = np.array(
                [abs(sp.dvalue_dz(float(zi))) for sp, zi in zip(specs, fr.z, strict=True)]
            )
            ident.std_structure = np.sqrt(np.diag(cov_s)) * dvdz
            ident.structure_terms = {
                k: (d * dvdz).tolist() for k, d in shifts.items()
            }  # fmt: skip
            set_intervals(ident, specs, fr.z, ident.covariance_robust_z + cov_s)
        check = _structure_check(parts[0], fr.residual[: parts[0].channels.size])
        advice = structure_advice(check)
        if advice:
            say(advice)
        for w in ident.warnings:
            say(f"warning: {w}")
        initial = {s.key: s.initial for s in specs}
        twin_values = {k: v for k, v in fr.values.items() if k != LATENCY_KEY}
        twin_initial = {k: v for k, v in initial.items() if k != LATENCY_KEY}
        lat_fit = fr.values.get(LATENCY_KEY, base.sensor.latency_s)
        per_log = []
        for r, x, sp in zip(rps, logs, splits, strict=True):
            cal, nom = r.run_many([twin_values, twin_initial], r.inputs.commands.shape[0])
            per_log.append(_traces(x, sp, cal, nom, lat_fit, base.sensor.latency_s))
        counters = dataclasses.asdict(rp.counters)
    finally:
        done = sys.exc_info()[0] is None  # else a raise unwinds: drop the replays not started
        for r in rps:
            r.close(wait=done)
        if pool is not None:
            pool.shutdown(wait=done, cancel_futures=True)
    counters["seconds"] = time.perf_counter() - t0
    first = per_log[0]
    y, y_cal, y_nom = first["measured"], first["calibrated"], first["nominal"]
    val = np.concatenate([p["val"] for p in per_log])
    est = np.concatenate([p["est"] for p in per_log])
    ys = [np.concatenate([p[k] for p in per_log]) for k in ("measured", "calibrated", "nominal")]
    cfg = objective.rp.config(twin_values)
    # the sensor's noise and drops were off for the replay only
    bs = base.sensor
    sensor = dataclasses.replace(
        cfg.sensor, noise_std_rad=bs.noise_std_rad, drop_probability=bs.drop_probability
    )
    sim = dataclasses.replace(cfg.sim, control_period_s=log.dt)  # the replay read it finer
    cfg = dataclasses.replace(cfg, sensor=sensor, sim=sim, name=f"{base.name}-calibrated")
    cfg, lat_written = with_latency(cfg, lat_fit)
    fit_val = fit_percent(ys[0][val], ys[1][val])
    fit_nom = fit_percent(ys[0][val], ys[2][val])
    say(
        f"validation free-run fit {fit_val:.1f} % (nominal {fit_nom:.1f} %);"
        f" {counters['twin_runs']} twin runs, {counters['seconds']:.1f} s"
    )
    return CalibrationResult(
        config=cfg,
        initial_config=base,
        values=dict(fr.values),
        initial=initial,
        identifiability=ident,
        fit_free_run_val_pct=fit_val,
        fit_nominal_val_pct=fit_nom,
        fit_free_run_est_pct=fit_percent(ys[0][est], ys[1][est]),
        split_index=split,
        t=log.t,
        measured_rad=y,
        calibrated_rad=np.asarray(y_cal),
        nominal_rad=np.asarray(y_nom),
        counters=counters,
        mode=mode,
        log_name=log.name,
        latency_written_s=lat_written if LATENCY_KEY in fr.values else None,
        sample_age_median_s=log.age_median_s,
        starts=fr.starts,
        per_log=per_log,
        structure_check=check,
    )


def _structure_check(o: Objective, r: np.ndarray) -> dict:
    """Whiteness of the first log's angle residual on its fit part, and its independence of
    the input (the driven chamber's measured pressure, else its valve state)."""
    log, n = o.rp.log, o.rows.size
    c = (log.driven_chambers() or [log.chamber])[0]
    if log.pressure_pa is not None and np.all(np.isfinite(log.pressure_pa[o.rows, c])):
        u = log.pressure_pa[o.rows, c]
    elif log.valves is not None:
        u = (log.valves[o.rows, c] == 1).astype(float) - (log.valves[o.rows, c] == 3)
    else:
        u = np.zeros(n)
    out = residual_whiteness(r[:n], u)
    out["advice"] = structure_advice(out)
    return out


def _as_list(x: object) -> list:
    return list(x) if isinstance(x, list | tuple) else [x]


def _traces(log: CalibrationLog, split: int, cal, nom, lat: float, lat0: float) -> dict:
    """One log's measured / calibrated / nominal angle and off-plane bend, its fit masks."""
    k = np.arange(len(log))
    val, est = log.valid & (k >= split), log.valid & (k < split)  # stale samples left out
    out = {
        "name": log.name,
        "chamber": log.chamber,
        "t": log.t,
        "split": split,
        "measured": log.angle_rad,
        "calibrated": np.asarray(cal.angle_at(log.angle_t, lat)[0]),
        "nominal": np.asarray(nom.angle_at(log.angle_t, lat0)[0]),
        "val": val,
        "est": est,
    }
    if log.perp_rad is not None and cal.fine_perp_rad is not None:
        out["perp_measured"] = log.perp_rad
        out["perp_calibrated"] = np.asarray(cal.perp_at(log.angle_t, lat)[0])
        out["perp_nominal"] = np.asarray(nom.perp_at(log.angle_t, lat0)[0])
    out["fit_val_pct"] = fit_percent(out["measured"][val], out["calibrated"][val])
    return out


def rank_structures(
    log: CalibrationLog | str | Path | list[CalibrationLog | str | Path],
    base: TwinConfig,
    params: str | list[str] | None,
    done: CalibrationResult,
    progress: Progress | None = None,
    **kwargs: object,
) -> list[dict]:
    """``--structure``: the calibration ``done`` beside the candidates the structure check
    names (twice the segments, shear, the neighbour chambers' area deviations, the least
    determined parameter left fixed at its start), each refitted from ``base`` (one start, no
    consider runs), ranked by the held-out free-run fit %."""
    logs = [x if isinstance(x, CalibrationLog) else load_log(x) for x in _as_list(log)]
    keys = list(done.values)
    seg = base.with_overrides(
        {"body.n_segments": 2 * base.body.n_segments,
         "sim.physics_dt_s": min(base.sim.physics_dt_s, 0.0005)}
    )  # fmt: skip
    near = sorted({(x.chamber + d) % 6 for x in logs for d in (-1, 1)} - {logs[0].chamber})
    asym = [k for k in (f"body.chamber_area_deviation[{i}]" for i in near) if k not in keys]
    scale = {sp.key: std_scale(sp) for sp in make_specs(base, keys, logs[0].dt)}
    rel = {
        k: (p["std_robust"] or math.inf)
        / max(abs(p["value"]) if scale[k] is None else scale[k], 1e-300)
        for k, p in done.parameters().items()
        if k != LATENCY_KEY
    }
    worst = max(rel, key=rel.get) if len(rel) > 1 else None
    shear = base.with_overrides({"body.shear": not base.body.shear})
    candidates = [
        (f"body.n_segments = {seg.body.n_segments}", seg, keys),
        (f"body.shear = {shear.body.shear}", shear, keys),
        ("chamber asymmetry: " + ", ".join(asym), base, keys + asym),
    ]  # fmt: skip
    if worst is not None:
        candidates.append((f"{worst} fixed at its start", base, [k for k in keys if k != worst]))
    say = progress or (lambda _m: None)
    out = [{"candidate": "as given", "fit_free_run_val_pct": done.fit_free_run_val_pct,
            "twin_runs": done.counters["twin_runs"], "params": keys}]  # fmt: skip
    skip = ("n_starts", "consider", "consider_priors", "progress")
    opts = {k: v for k, v in kwargs.items() if k not in skip}
    for name, cfg, ks in candidates:
        say(f"structure candidate: {name}")
        try:
            r = calibrate(logs, cfg, ks, n_starts=1, consider=False, **opts)  # type: ignore[arg-type]
        except (CalibrationError, ConfigError) as exc:
            out.append({"candidate": name, "error": str(exc).splitlines()[0]})
            continue
        out.append({"candidate": name, "fit_free_run_val_pct": r.fit_free_run_val_pct,
                    "twin_runs": r.counters["twin_runs"], "params": ks,
                    "values": dict(r.values)})  # fmt: skip
    return sorted(out, key=lambda d: -d.get("fit_free_run_val_pct", -math.inf))
