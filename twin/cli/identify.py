"""``twin identify``: the options, the run, and the paper's experiment on the twin or the rig.

The caller owns the plant: without ``--data``, :func:`run_identify` builds the excitation schedule
and hands it to ``collect``, which plays it (twin or rig) and returns the samples.
Standalone, ``python -m twin.cli.identify --data run.csv`` fits a recorded log.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from controllers.arx_model import ArxModel, ArxModelError
from twin.cli.args import out_dir, port
from twin.cli.config import add_config_arguments, chamber_index, config_from_args
from twin.cli.inputs import check_identify
from twin.cli.runfolder import new_run_dir
from twin.experiments.identification import play_schedule
from twin.experiments.runlog import write_json
from twin.ident.data import IdentData, IdentificationError, from_arrays, split
from twin.ident.excitation import KINDS, Schedule, make_schedule
from twin.ident.fit import METHODS
from twin.ident.logs import DEFAULT_OUTPUT_COLUMN, TIME_COLUMN, from_record, load_log
from twin.ident.report import format_table, identification_dict, jsonable, selected_model
from twin.ident.select import grid_search, parse_range

MODEL_FILE = "arx_model.json"
FIGURE_FILE = "identify.png"
MAX_ORDER = 50
REPORT_FILE = "identification.json"
DEFAULT_OUT = "runs/identify"

Collected = Any  # a RunRecord-like object, or a (t [s], u [Pa], y [rad]) triple of arrays
DEFAULTS: dict[str, Any] = {
    "order": None,
    "orders": "1-6",
    "nb": None,
    "delay": 0,
    "method": "ls",
    "offset": "initial",
    "excitation": "cycle",
    "cycles": 10,
    "chamber": None,
    "dt": 0.02,
    "p_max_kpa": 40.0,
    "duration": None,
    "seed": 0,
    "data": None,
    "input_column": None,
    "output_column": DEFAULT_OUTPUT_COLUMN,
    "resample": False,
    "validation_fraction": 0.3,
    "columns": None,
    "export": None,
    "json": False,
    "out": DEFAULT_OUT,
}


def add_identify_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the identification options to ``parser`` (and return it).

    Options the parser already has (e.g. ``--chamber``, ``--seed``, ``--json``, ``--out`` from the
    caller's own groups) are left alone; :func:`run_identify` then reads whatever the caller stored
    under the same attribute name, or the defaults here.
    """
    taken = parser._option_string_actions  # argparse keeps no public registry of option strings

    def add(group: Any, *flags: str, **kw: Any) -> None:
        if not any(f in taken for f in flags):
            group.add_argument(*flags, **kw)

    g = parser.add_argument_group("model structure")
    orders = g.add_mutually_exclusive_group()
    add(orders, "--order", type=int, help="fit this n only (m from --nb, default n)")
    add(orders, "--orders", default="1-6", help="grid of n, e.g. 1-6 or 2,3 (default %(default)s)")
    add(g, "--nb", help="m (input order): N, LO-HI or list (default: same as n)")
    add(g, "--delay", type=int, default=0, help="extra input delay [samples]; nk = delay + 1")
    add(g, "--method", choices=METHODS, default="ls", help="ls or iv (default ls)")
    add(
        g,
        "--offset",
        choices=("initial", "mean", "none"),
        default="initial",
        help="operating point subtracted before fitting (default: rest before the input moves)",
    )
    e = parser.add_argument_group("excitation (when no --data)")
    add(e, "--excitation", choices=KINDS, default="cycle")
    add(e, "--cycles", type=int, default=10, help="inflate-hold-deflate cycles (2 s each)")
    add(
        e,
        "--chamber",
        type=chamber_index,
        default=None,
        help="chamber 0..5 (default 0 / the log's)",
    )
    add(e, "--dt", type=float, default=DEFAULTS["dt"], help="control period [s]")
    add(e, "--p-max-kpa", type=float, default=DEFAULTS["p_max_kpa"], help="PRBS/steps max [kPa]")
    add(e, "--duration", type=float, default=None, help="PRBS/steps length [s] (cycles x 2 s)")
    add(e, "--seed", type=int, default=0, help="seed of the random steps")
    d = parser.add_argument_group("data")
    add(d, "--data", metavar="FILE.csv", help="fit this run CSV instead of running")
    add(d, "--input-column", default=None, help="default p{chamber}_kpa")
    add(d, "--output-column", default=DEFAULT_OUTPUT_COLUMN)
    add(d, "--resample", action="store_true", help="interpolate jittered logs to Ts")
    add(
        d,
        "--columns",
        metavar="time=T,input=U,output=Y",
        help="column names of a log from another tool (units from their suffix: _s, _kpa, _pa,"
        " _deg, _rad; none = SI); overrides --input-column/--output-column",
    )
    add(d, "--validation-fraction", type=float, default=0.3, help="held-out share (cycles)")
    o = parser.add_argument_group("output")
    add(o, "--json", action="store_true", help="print the report as JSON")
    add(o, "--out", default=DEFAULT_OUT, metavar="DIR", help="where the files go")
    add(
        o,
        "--export",
        metavar="MODEL.mat",
        help="also write the model in MATLAB's idpoly convention (A, B, nk, Ts) to this file",
    )
    return parser


def with_defaults(args: argparse.Namespace) -> argparse.Namespace:
    """``args`` completed with the defaults of options the caller's parser did not take from us."""
    full = {k: getattr(args, k, v) for k, v in DEFAULTS.items()}
    full["out"] = full["out"] or DEFAULT_OUT
    return argparse.Namespace(**full)


def build_schedule(args: argparse.Namespace) -> Schedule:
    """The excitation schedule the options describe."""
    from twin.physics.config import MAX_SAMPLES

    chamber = 0 if args.chamber is None else int(args.chamber)
    if not (math.isfinite(args.dt) and 0 < args.dt <= 1.0):
        raise IdentificationError(f"--dt = {args.dt!r} s; allowed: 0 < dt <= 1")
    length = args.duration if args.duration is not None else 2.0 * args.cycles
    if args.cycles >= 1 and not (math.isfinite(length) and 0 < length / args.dt <= MAX_SAMPLES):
        raise IdentificationError(
            f"excitation length {length!r} s (--cycles x 2 s or --duration); allowed: > 0 and"
            f" at most {MAX_SAMPLES:.0e} samples ({MAX_SAMPLES * args.dt:g} s)"
        )
    if not (math.isfinite(args.p_max_kpa) and 0 < args.p_max_kpa <= 1e3):
        raise IdentificationError(f"--p-max-kpa = {args.p_max_kpa!r}; allowed: 0 < p <= 1000")
    if args.excitation == "cycle":
        return make_schedule("cycle", cycles=args.cycles, dt=args.dt, chamber=chamber)
    duration = args.duration if args.duration is not None else 2.0 * args.cycles
    kw: dict[str, Any] = {
        "duration_s": duration,
        "dt": args.dt,
        "chamber": chamber,
        "p_max_pa": args.p_max_kpa * 1e3,
    }
    if args.excitation == "steps":
        kw["seed"] = args.seed
    return make_schedule(args.excitation, **kw)


def _grid(args: argparse.Namespace) -> tuple[list[int], list[int]]:
    """The (n, m) grid of the options, checked (one-line errors before any experiment runs)."""
    n_values = [int(args.order)] if args.order is not None else parse_range(args.orders)
    m_values = parse_range(args.nb) if args.nb is not None else n_values
    for flag, values in (("--order/--orders", n_values), ("--nb", m_values)):
        if not values or min(values) < 1 or max(values) > MAX_ORDER:
            raise IdentificationError(f"{flag} = {values}; allowed: integers 1..{MAX_ORDER}")
    vf = args.validation_fraction
    if not (math.isfinite(vf) and 0.0 < vf < 1.0):
        raise IdentificationError(f"validation fraction = {vf!r}; allowed: 0 < fraction < 1")
    if not 0 <= int(args.delay) <= MAX_ORDER:
        raise IdentificationError(f"--delay = {args.delay}; allowed: 0..{MAX_ORDER} samples")
    return n_values, m_values


def parse_columns(args: argparse.Namespace) -> str:
    """Apply ``--columns time=..,input=..,output=..`` to ``args``; returns the time column."""
    if not args.columns:
        return TIME_COLUMN
    roles: dict[str, str] = {}
    for part in str(args.columns).split(","):
        key, sep, name = part.partition("=")
        key, name = key.strip(), name.strip()
        if not sep or key not in ("time", "input", "output") or not name or key in roles:
            raise IdentificationError(
                f"--columns {args.columns!r}; allowed: time=NAME,input=NAME,output=NAME"
                " (each role once)"
            )
        roles[key] = name
    if "input" in roles:
        args.input_column = roles["input"]
    if "output" in roles:
        args.output_column = roles["output"]
    return roles.get("time", TIME_COLUMN)


def input_delay_of(column: str) -> int:
    """``command_to_input_delay`` of a model whose input is ``column``: a model of the MEASURED
    chamber pressure (``p{c}_kpa``) tells the SMC that a setpoint sent now is what the next sample
    measures (1); any other input is taken as the command itself (0)."""
    return 1 if column.startswith("p") and column.endswith("_kpa") else 0


def collected_data(result: Collected, schedule: Schedule, args: argparse.Namespace) -> IdentData:
    """What ``collect`` returned, as identification data (cycles from the schedule if needed)."""
    if isinstance(result, tuple | list) and len(result) == 3:
        t, u, y = (np.asarray(x, dtype=float) for x in result)
        # Sample k is measured at the start of control period k; one extra final sample is fine.
        starts = schedule.cycle_starts if 0 <= t.size - len(schedule) <= 1 else None
        src = {"collected": "arrays", "schedule": schedule.to_dict()}
        return from_arrays(t, u, y, dt=schedule.dt, cycle_starts=starts, source=src)
    data = from_record(result, args.output_column, args.input_column, args.resample)
    if schedule.kind != "cycle":
        # Inflate onsets of an inner pressure regulator are not excitation cycles.
        data.cycle_starts = np.zeros(0, dtype=int)
    elif data.cycle_starts.size == 0 and 0 <= len(data) - len(schedule) <= 1:
        data.cycle_starts = schedule.cycle_starts.copy()
    data.source["schedule"] = schedule.to_dict()
    return data


def run_identify(
    args: argparse.Namespace, collect: Callable[[Schedule], Collected] | None = None
) -> int:
    """Fit the order grid, select on held-out data, report, write ``arx_model.json`` and
    ``identification.json`` into ``args.out``.

    Returns 0 on success, 1 if the selected model is unstable (files still written), 2 for bad
    input (one line on stderr).
    """
    args = with_defaults(args)
    try:
        n_values, m_values = _grid(args)
        time_column = parse_columns(args)
        if args.data:
            data = load_log(
                args.data,
                args.output_column,
                args.input_column,
                args.chamber,
                args.resample,
                (max(n_values), max(m_values), args.delay),
                time_column=time_column,
            )
            schedule_info = None
        else:
            if collect is None:
                raise IdentificationError("no --data given and no plant to collect data from")
            schedule = build_schedule(args)
            data = collected_data(collect(schedule), schedule, args)
            schedule_info = schedule.to_dict()
        est, val = split(data, args.validation_fraction)
        sel = grid_search(est, val, n_values, m_values, args.delay, args.method, args.offset)
        provenance = {
            "data_file": args.data,
            "schedule": schedule_info,
            "method": args.method,
            "grid": {"n": n_values, "m": m_values, "delay": args.delay},
            "validation_fraction": args.validation_fraction,
            "offset": args.offset,
        }
        model = selected_model(sel, est, val, provenance)
        delay = input_delay_of(str(data.source.get("input_column", "")))
        model = replace(model, meta={**model.meta, "command_to_input_delay": delay})
        report = identification_dict(sel, est, val, provenance, model)
        report["command_to_input_delay"] = delay
    except (IdentificationError, ArxModelError) as exc:
        print(f"twin identify: error: {exc}", file=sys.stderr)
        return 2
    try:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        model_path = model.save(out / MODEL_FILE)
        report_path = write_json(out / REPORT_FILE, report)
        figure = _figure(out / FIGURE_FILE, model, val if len(val) else est, data.source)
        if args.export:
            from twin.ident.export import export_mat

            export_mat(model, args.export)
    except OSError as exc:
        print(
            f"twin identify: error: cannot write to {args.out!r}: {exc.strerror}", file=sys.stderr
        )
        return 2
    if args.json:
        print(json.dumps(jsonable(report), indent=2))
    else:
        print(format_table(sel, model.y_unit, model.u_unit))
        print(
            f"command_to_input_delay = {delay} sample(s) (input column"
            f" {data.source.get('input_column')}: {'measured pressure' if delay else 'command'})"
        )
        print(f"wrote {model_path}, {report_path} and {figure}")
    for w in model.meta["identification"].get("warnings", []):
        print(f"twin identify: warning: {w}", file=sys.stderr)
    if not model.is_stable():
        print("twin identify: warning: the selected model is unstable", file=sys.stderr)
        return 1
    return 0


def _figure(path: Path, model: ArxModel, val: IdentData, source: dict[str, Any]) -> Path:
    from twin.figures.identification import identify_png
    from twin.ident.diagnostics import model_diagnostics

    where = source.get("file") or "the twin"
    title = (
        f"ARX n={model.n} m={model.m} nk={model.delay + 1}, chamber {source.get('chamber')},"
        f" input {source.get('input_column')}, output {source.get('output_column')} ({where})"
    )
    return identify_png(path, model_diagnostics(model, val), title)


def main(argv: Sequence[str] | None = None) -> int:
    parser = add_identify_arguments(
        argparse.ArgumentParser(prog="identify", description="ARX identification (paper eq. 2)")
    )
    return run_identify(parser.parse_args(argv))


# ---- twin identify: the paper's experiment on the twin or the rig -------------------------
def cmd_identify(args: argparse.Namespace) -> int:
    """``twin identify``: the paper's experiment on the twin (or the rig), or a log with --data."""
    cfg = config_from_args(args)
    check_identify(args, cfg)
    if getattr(args, "dt", None) in (None, 0.02):
        args.dt = cfg.sim.control_period_s
    if args.chamber is None and not args.data:
        args.chamber = cfg.experiment.chamber  # a log names its chamber in its header
    opts = with_defaults(args)
    n_values, m_values = _grid(opts)  # orders, columns and the log checked before any folder
    time_column = parse_columns(args)
    if args.data:
        load_log(args.data, args.output_column, args.input_column, args.chamber, args.resample,
                 (max(n_values), max(m_values), opts.delay), time_column=time_column)  # fmt: skip
    else:
        build_schedule(opts)
    folder = new_run_dir("identify", args.out)
    args.out = str(folder)
    if getattr(args, "rig", None) and not args.data:
        # board timestamps jitter by a fraction of a millisecond; refit on the Ts grid rather
        # than refuse data that took the whole experiment to collect
        args.resample = True

    def collect(schedule):
        from twin.cli.commands import open_plant
        from twin.cli.output import track_plant

        plant, session, _ = open_plant(args, cfg, folder, schedule.chamber)
        plant = track_plant(plant, len(schedule), "identify: excitation", args)
        with session:  # on the rig: samples streamed to rig_stream.csv, exhaust-all at the end
            record = play_schedule(plant, schedule)
        if not getattr(args, "rig", None):
            plant.close()
        record.write_csv(folder / "timeseries.csv")
        (folder / "config.toml").write_text(cfg.to_toml())
        return record

    rc = run_identify(args, None if args.data else collect)
    if rc in (0, 1):
        if not getattr(args, "no_rrd", False):
            record_identification(folder, args)
    return rc


def record_identification(folder, args: argparse.Namespace) -> None:
    """``run.rrd`` of an identification: input, output and the selected model's free-run output."""
    from twin import viz
    from twin.ident import load_log, simulate

    folder = Path(folder)
    log = Path(args.data) if args.data else folder / "timeseries.csv"
    data = load_log(log, args.output_column, args.input_column, args.chamber, args.resample,
                    time_column=parse_columns(args))  # fmt: skip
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


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "identify",
        help="ARX identification: the paper's experiment or a log",
        conflict_handler="resolve",
    )
    add_config_arguments(p)
    p.add_argument(
        "--rig", type=port, metavar="PORT", help="play the experiment on the serial rig at PORT"
    )
    p.add_argument("--no-rrd", action="store_true", help="do not write the Rerun recording")
    p.add_argument(
        "--out",
        type=out_dir,
        metavar="DIR",
        default=None,
        help="run folder (default: runs/identify-<UTC time>)",
    )
    p.add_argument(
        "--chamber",
        type=chamber_index,
        default=None,
        help="chamber 0..5 (default: the log's header with --data, else the config's)",
    )
    p.add_argument("--overwrite", action="store_true", help="allow --out to be a non-empty folder")
    add_identify_arguments(p)
    p.set_defaults(handler=cmd_identify)


if __name__ == "__main__":
    raise SystemExit(main())
