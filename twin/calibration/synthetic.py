"""Logs made by the twin itself, for tests and the benchmark: the paper's inflate-hold-deflate
cycles (``twin.ident.excitation.cycle_schedule``) played on a ``TwinPlant`` and recorded in the
run CSV format, with the config's own sensor noise and latency."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twin.experiments.runlog import RunRecord
from twin.ident.excitation import cycle_schedule
from twin.physics.config import TwinConfig
from twin.physics.twin_plant import TwinPlant
from twin.plant import InitialState


def cycle_record(
    cfg: TwinConfig, cycles: int, *, inflate_s: float = 0.4, hold_s: float = 0.6,
    exhaust_s: float = 1.0, settle_s: float = 0.5, late_s: np.ndarray | None = None,
) -> RunRecord:  # fmt: skip
    """``cycles`` inflate/hold/exhaust cycles of ``cfg.experiment.chamber``; sample k is read at
    the start of period k, before that period's command acts.

    ``late_s`` (one value per period, 0 <= late < period [s]): period k's command acts that
    long after the period's start, as a board applies commands that a loaded host sent late;
    the record then carries the board's columns (``valves_since_s``, ``valve_changes``) and
    the board-applied (commanded) valve states, as a protocol v3 rig log does."""
    dt, ch = cfg.sim.control_period_s, cfg.experiment.chamber
    sched = cycle_schedule(cycles, dt, ch, inflate_s, hold_s, exhaust_s)
    plant = TwinPlant(cfg)
    ms = [plant.reset(InitialState(settle_s=settle_s))]
    applied = [ms[0].valve_state.copy()]
    since, changes = [-dt], [0]
    for k in range(len(sched)):
        cmd = sched.command(k)
        if late_s is None:
            plant.write(cmd)
        else:
            plant.write_at(cmd, float(late_s[k]))
            state = np.asarray(cmd.values, dtype=np.int8)
            new = bool(np.any(state != applied[-1]))
            since.append(k * dt + float(late_s[k]) if new else since[-1])
            changes.append((changes[-1] + int(new)) % 256)
            applied.append(state)
        plant.advance()
        ms.append(plant.read())
    plant.close()
    n = len(ms)
    timing = {}
    if late_s is not None:
        timing = {"valves_since_s": np.array(since), "valve_changes": np.array(changes, float)}
    valves = np.array(applied) if late_s is not None else np.array([m.valve_state for m in ms])
    return RunRecord(
        dt=dt,
        chamber=ch,
        t_s=np.array([m.t_s for m in ms]),
        angle_rad=np.array([m.angle_rad for m in ms]),
        direction_rad=np.array([m.direction_rad for m in ms]),
        signed_angle_rad=np.array([m.signed_angle_rad(ch) for m in ms]),
        reference_rad=np.zeros(n),
        command_pa=np.zeros(n),
        pressure_pa=np.array([m.pressure_pa for m in ms]),
        valve_state=valves,
        fresh=np.array([m.fresh for m in ms]),
        sample_age_s=np.array([m.sample_age_s for m in ms]),
        meta={"plant": "twin", "schedule": sched.to_dict()},
        **timing,
    )


def write_cycle_log(cfg: TwinConfig, cycles: int, path: str | Path, **kwargs) -> Path:
    """:func:`cycle_record` written as a run CSV at ``path``."""
    return cycle_record(cfg, cycles, **kwargs).write_csv(path)


# the generating values of the mismatched robots (the fit starts from the paper preset)
MISMATCH_TRUTH = {
    "body.youngs_modulus_pa": 80e3,
    "body.damping_beta_s": 0.018,
    "body.plate_mass_kg": 0.012,
    "sensor.latency_s": 0.015,
}


def mismatched_robot(seed: int) -> tuple[TwinConfig, dict[str, object]]:
    """A robot the default twin cannot represent exactly, drawn for ``seed``: chamber area,
    radius and wall stiffness deviations (normal, 3 %, 2 %, 5 %), 5, 8 or 10 segments, shear
    or not, sensor noise 0.1-0.5 deg, 0-5 % dropped samples, a bias (normal, 0.2 deg), the
    ``MISMATCH_TRUTH`` values. Returns (config, the structural draws for reports)."""
    rng = np.random.default_rng(seed)
    draws: dict[str, object] = {
        "body.chamber_area_deviation": tuple(float(x) for x in np.round(rng.normal(0, 0.03, 6), 4)),
        "body.chamber_radius_deviation": tuple(
            float(x) for x in np.round(rng.normal(0, 0.02, 6), 4)
        ),
        "body.wall_stiffness_deviation": tuple(
            float(x) for x in np.round(rng.normal(0, 0.05, 6), 4)
        ),
        "body.n_segments": int(rng.choice([5, 8, 10])),
        "body.shear": bool(rng.random() < 0.5),
        "sensor.noise_std_rad": float(np.radians(rng.uniform(0.1, 0.5))),
        "sensor.drop_probability": float(rng.uniform(0.0, 0.05)),
        "sensor.bias_rad": float(np.radians(rng.normal(0, 0.2))),
        "sensor.seed": int(seed),
    }
    over = {**MISMATCH_TRUTH, **draws}
    if draws["body.n_segments"] == 10:
        over["sim.physics_dt_s"] = 0.0005  # 10 disks need a finer step (the config says so)
    return TwinConfig().with_overrides(over), draws
