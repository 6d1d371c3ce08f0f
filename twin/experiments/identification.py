"""Identification experiments played on the twin (or any plant): schedules and the default model."""

from __future__ import annotations

import math
from dataclasses import replace

from controllers.arx_model import ArxModel
from twin.experiments.episode import Commands, run_episode, signed_pressure
from twin.experiments.runlog import RunRecord
from twin.physics.config import TwinConfig
from twin.plant import Command, InitialState, Plant


def play_schedule(plant: Plant, schedule, *, settle_s: float = 0.5) -> RunRecord:
    """Play an excitation schedule from rest and record every control period.

    Sample k is measured at the start of period k, before that period's command acts.
    """
    if not math.isclose(schedule.dt, plant.control_period_s, rel_tol=1e-9):
        raise ValueError(
            f"schedule dt = {schedule.dt:g} s differs from the plant's control period"
            f" {plant.control_period_s:g} s; allowed: equal"
        )
    c = schedule.chamber

    def command(k: int) -> tuple[Command, float]:
        cmd = schedule.command(k)
        return cmd, float(cmd.values[c]) if schedule.kind != "cycle" else 0.0

    ep = run_episode(plant, InitialState(settle_s=settle_s), [Commands(len(schedule), c, command)])
    return ep.recorder.record(schedule.dt, c, meta={"schedule": schedule.to_dict()})


def identify_default_model(
    cfg: TwinConfig, *, duration_s: float = 20.0, n: int = 3, m: int = 2, seed: int = 0
) -> ArxModel:
    """The model the SMC uses when none is given: an ARX (eq. 2) fitted on this twin.

    Recipe. Excitation: random pressure setpoint steps of the experiment's chamber (8 levels in
    [0, supply], holds of 2 to 20 control periods, ``duration_s`` [s]); the paper's 2 s
    inflate-hold-deflate cycle repeats one slow step shape and leaves the input timing
    unidentified. Input column: the MEASURED signed chamber pressure p(t_k) at each sample
    (the paper's "input air pressure"), so that the loop can feed the SMC, through
    ``u_applied_prev``, exactly the quantity the model was fitted on. A commanded-setpoint (or
    end-of-period pressure) column is non-minimum phase at Ts = 20 ms: the plant has relative
    degree 2 from pressure to angle, its sampling zero lies near -0.93 even with an ideal
    actuator and outside the unit circle with any valve lag (B1 > B0), and the SMC inverts B(z).
    Orders n = 3 (the paper's), m = 2: one zero, inside the unit circle; least squares, scored
    on the held-out last 30 %. Not cached: keep the result (``ControllerDesign`` does).
    """
    from twin.ident import from_arrays, split, steps_schedule
    from twin.ident.report import selected_model
    from twin.ident.select import grid_search
    from twin.physics.twin_plant import TwinPlant

    dt, ch = cfg.sim.control_period_s, cfg.experiment.chamber
    schedule = steps_schedule(
        duration_s,
        dt,
        ch,
        cfg.pneumatics.supply_pressure_pa,
        levels=8,
        hold_min_s=2 * dt,
        hold_max_s=20 * dt,
        seed=seed,
    )
    plant = TwinPlant(cfg)
    try:
        record = play_schedule(plant, schedule)
    finally:
        plant.close()
    u = signed_pressure(record.pressure_pa, ch)
    source = {
        "plant": "twin",
        "input": "measured signed chamber pressure p(t_k)",
        "chamber": ch,
        "schedule": schedule.to_dict(),
    }
    data = from_arrays(record.t_s, u, record.signed_angle_rad, dt, source=source)
    est, val = split(data, 0.3)
    sel = grid_search(est, val, [n], [m], 0, "ls", "initial")
    model = selected_model(sel, est, val, {**source, "preset": cfg.name})
    # The input column is the pressure MEASURED at each sample: it is already set when the
    # controller acts, and a setpoint commanded now is what the next sample measures.
    model = replace(model, meta={**model.meta, "command_to_input_delay": 1})
    return model


class SignedSteps:
    """Plays a fixed signed command sequence [Pa] behind the controller API (identification;
    any open-loop replay of commands)."""

    takes_applied_input = False

    def __init__(self, commands_pa, dt: float) -> None:
        self.u, self.dt, self.k = list(commands_pa), float(dt), 0

    def reset(self, theta0_rad: float, u0_pa: float = 0.0, theta_ref_rad=None) -> None:
        self.k = 0

    def step(self, theta_rad: float, theta_ref_next_rad: float) -> float:
        u = self.u[self.k] if self.k < len(self.u) else 0.0
        self.k += 1
        return float(u)

    def signals(self) -> dict[str, float]:
        return {}


def signed_steps(n: int, p_max_pa: float, seed: int = 0, levels: int = 9) -> list[float]:
    """``n`` signed pressure commands [Pa]: random levels in [-p_max, p_max] (``levels`` of
    them, 0 included), each held 2 to 20 periods."""
    import numpy as np

    rng = np.random.default_rng(int(seed))
    grid = np.linspace(-p_max_pa, p_max_pa, int(levels))
    out: list[float] = []
    while len(out) < n:
        out += [float(rng.choice(grid))] * int(rng.integers(2, 21))
    return out[:n]


def identify_command_model(
    cfg: TwinConfig, *, duration_s: float = 20.0, n: int = 4, m: int = 2, seed: int = 0
) -> ArxModel:
    """The model of the tracking SMC (``controllers.smc_tracking``): an ARX from the SIGNED
    COMMAND u(k) [Pa] (the setpoint of period k, both chambers) to the angle [rad].

    Recipe. The deactuation's own start (the chamber held at the actuation pressure, released),
    then ``duration_s`` of random signed setpoint steps (9 levels in [-supply, supply], holds of
    2 to 20 periods), both the released and the opposite chamber; least squares, orders n = 4,
    m = 2 (one zero, inside the unit circle), scored on the held-out last 30 %, no offsets (the
    robot rests at 0 with every chamber vented). The regulator reaches a setpoint within the
    period, so the command is the input the body feels during it (fit 93 % free run on the
    held-out data against 76 % for the measured-pressure model on its steps).
    """
    from twin.experiments.episode import DeactuationSpec, run_deactuation
    from twin.ident import from_arrays, grid_search, split
    from twin.ident.report import selected_model
    from twin.physics.twin_plant import TwinPlant

    dt, e = cfg.sim.control_period_s, cfg.experiment
    periods = round(duration_s / dt)
    commands = signed_steps(periods, cfg.pneumatics.supply_pressure_pa, seed)
    spec = DeactuationSpec(e.chamber, e.actuation_pressure_pa, e.settle_s, e.pre_release_s,
                           periods * dt)  # fmt: skip
    plant = TwinPlant(cfg)
    try:
        run = run_deactuation(plant, SignedSteps(commands, dt), spec)
    finally:
        plant.close()
    source = {
        "plant": "twin",
        "input": "signed command u(k) (setpoint of period k)",
        "chamber": e.chamber,
        "schedule": {"kind": "signed steps", "periods": periods, "seed": seed, "levels": 9},
    }
    data = from_arrays(run.t_s, run.command_pa, run.signed_angle_rad, dt, source=source)
    est, val = split(data, 0.3)
    sel = grid_search(est, val, [n], [m], 0, "ls", "none")
    model = selected_model(sel, est, val, {**source, "preset": cfg.name})
    # the hold it started from: its static gain theta0 / u0 is the tracking SMC's hold reference
    hold = {
        "theta0_rad": float(run.signed_angle_rad[run.release_index]),
        "u0_pa": float(e.actuation_pressure_pa),
    }
    return replace(model, meta={**model.meta, "command_to_input_delay": 0, "hold": hold})
