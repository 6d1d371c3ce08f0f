"""Identification experiments played on the twin (or any plant), and ``twin identify``."""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

from controllers.arx_model import ArxModel
from twin.experiment import RunRecorder, signed_pressure
from twin.physics.config import TwinConfig
from twin.plant import InitialState, Plant
from twin.runlog import RunRecord


def play_schedule(plant: Plant, schedule, *, settle_s: float = 0.5) -> RunRecord:
    """Play an excitation schedule from rest and record every control period.

    Sample k is measured at the start of period k, before that period's command acts.
    """
    if not math.isclose(schedule.dt, plant.control_period_s, rel_tol=1e-9):
        raise ValueError(
            f"schedule dt = {schedule.dt:g} s differs from the plant's control period"
            f" {plant.control_period_s:g} s; allowed: equal"
        )
    n = len(schedule)
    rec = RunRecorder(n + 1)
    m = plant.reset(InitialState(settle_s=settle_s))
    c = schedule.chamber
    for k in range(n):
        command = schedule.command(k)
        rec.add(m, c, 0.0, float(command.values[c]) if schedule.kind != "cycle" else 0.0, {}, None)
        plant.write(command)
        plant.advance()
        m = plant.read()
    rec.add(m, c, 0.0, 0.0, {}, None)
    return rec.record(schedule.dt, c, meta={"schedule": schedule.to_dict()})


_MODEL_CACHE: dict[tuple, ArxModel] = {}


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
    on the held-out last 30 %. Cached per configuration within the process.
    """
    from twin.ident import from_arrays, split, steps_schedule
    from twin.ident.report import selected_model
    from twin.ident.select import grid_search
    from twin.physics.twin_plant import TwinPlant

    key = (cfg, float(duration_s), int(n), int(m), int(seed))
    if key in _MODEL_CACHE:
        return _MODEL_CACHE[key]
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
    _MODEL_CACHE[key] = model
    return model


def cmd_identify(args: argparse.Namespace) -> int:
    """``twin identify``: the paper's experiment on the twin (or the rig), or a log with --data."""
    from twin.cli_config import config_from_args
    from twin.ident.cli import run_identify
    from twin.runfolder import new_run_dir

    cfg = config_from_args(args)
    if getattr(args, "dt", None) in (None, 0.02):
        args.dt = cfg.sim.control_period_s
    if args.chamber is None:
        args.chamber = cfg.experiment.chamber
    folder = new_run_dir("identify", args.out)
    args.out = str(folder)
    if getattr(args, "rig", None) and not args.data:
        # board timestamps jitter by a fraction of a millisecond; refit on the Ts grid rather
        # than refuse data that took the whole experiment to collect
        args.resample = True

    def collect(schedule):
        from twin.commands import open_plant

        plant, session, _ = open_plant(args, cfg, folder, schedule.chamber)
        with session:  # on the rig: samples streamed to rig_stream.csv, exhaust-all at the end
            record = play_schedule(plant, schedule)
        if not getattr(args, "rig", None):
            plant.close()
        record.write_csv(folder / "timeseries.csv")
        (folder / "config.toml").write_text(cfg.to_toml())
        return record

    rc = run_identify(args, None if args.data else collect)
    if rc in (0, 1):
        _mark_input_delay(folder / "arx_model.json", args.input_column)
        if not getattr(args, "no_rrd", False):
            record_identification(folder, args)
    return rc


def _mark_input_delay(model_path, input_column: str | None) -> None:
    """A model of the MEASURED chamber pressure (the default input column ``p{c}_kpa``) tells the
    SMC that a setpoint sent now is what the next sample measures (``input_delay`` = 1)."""
    column = input_column or "p_kpa"
    if not (column.startswith("p") and column.endswith("_kpa")):
        return
    model = ArxModel.load(model_path)
    meta = {**model.meta, "command_to_input_delay": 1}
    replace(model, meta=meta).save(model_path)


def record_identification(folder, args: argparse.Namespace) -> None:
    """``run.rrd`` of an identification: input, output and the selected model's free-run output."""
    from pathlib import Path

    from twin import viz
    from twin.ident import load_log, simulate

    folder = Path(folder)
    log = Path(args.data) if args.data else folder / "timeseries.csv"
    data = load_log(log, args.output_column, args.input_column, args.chamber, args.resample)
    model = ArxModel.load(folder / "arx_model.json")
    y_sim = simulate(model, data.u, data.y)
    deg = 180.0 / math.pi
    viz.record_series(
        folder / "run.rrd",
        {
            "input pressure": (data.t, data.u * 1e-3),
            "measured angle": (data.t, data.y * deg),
            f"model free run (n={model.n}, m={model.m})": (data.t, y_sim * deg),
        },
        {"input pressure": "kPa", "measured angle": "deg",
         f"model free run (n={model.n}, m={model.m})": "deg"},
        "identification",
    )  # fmt: skip


def register(sub, add_config_arguments, _add_controller_arguments, _add_output_arguments) -> None:
    from twin.ident.cli import add_identify_arguments

    p = sub.add_parser(
        "identify",
        help="ARX identification: the paper's experiment or a log",
        conflict_handler="resolve",
    )
    add_config_arguments(p)
    p.add_argument("--rig", metavar="PORT", help="play the experiment on the serial rig at PORT")
    p.add_argument("--no-rrd", action="store_true", help="do not write the Rerun recording")
    p.add_argument(
        "--out", metavar="DIR", default=None, help="run folder (default: runs/identify-<UTC time>)"
    )
    p.add_argument("--chamber", type=int, default=None, help="chamber 0..5 (default: the config's)")
    add_identify_arguments(p)
    p.set_defaults(handler=cmd_identify)
