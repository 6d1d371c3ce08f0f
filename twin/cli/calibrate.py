"""``twin calibrate``: fit the twin's physical parameters to a run log (sim-to-real).

``--data LOG.csv`` calibrates on a recorded softtwin log (rig or twin); ``--rig PORT`` first plays
the paper's inflate-hold-deflate experiment on the rig (the code path of ``twin identify --rig``:
``open_plant`` and ``play_schedule``) and calibrates on the log it recorded. The engine is
``twin.calibration.calibrate``; this module only parses, prints and writes the run folder:

- ``config.toml``: the calibrated twin (``twin simulate --config`` reads it back);
- ``calibration.json``: values, stds, correlations, warnings, counters;
- ``calibration.png``: measured vs calibrated vs nominal twin on the held-out cycles + the table;
- ``calibration.rrd``: the three angle traces (``twin view`` opens it);
- with ``--rig``: ``timeseries.csv`` (the recorded log) and the rig's stream and status files.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path
from typing import Any

from twin.cli.args import out_dir, port, workers
from twin.cli.cluster_args import add_cluster_arguments, checked_cluster
from twin.cli.config import add_config_arguments, config_from_args
from twin.cli.inputs import check_calibrate
from twin.cli.output import print_json, progress, say
from twin.cli.runfolder import new_run_dir

RIG_LOG = "timeseries.csv"


class _BadInput(Exception):
    """One-line message for ``twin calibrate: error: ...`` and exit code 2."""


def _error(text: str) -> Exception:
    return _BadInput(text)


def _positive_int(name: str, value: int, lo: int = 1, hi: int = 64) -> int:
    if not lo <= value <= hi:
        raise _error(f"{name} = {value}; allowed: {lo}..{hi}")
    return value


def record_on_rig(
    args: argparse.Namespace, cfg: Any, folder: Path, chamber: int | None = None
) -> Path:
    """Play ``args.cycles`` paper cycles of ``chamber`` (default the config's) on the rig at
    ``args.rig`` (exactly as ``twin identify --rig --chamber``); write the record as
    ``folder/timeseries.csv`` (``timeseries_chamber<i>.csv`` for a given chamber) and return it."""
    from twin.cli.commands import open_plant
    from twin.cli.identify import build_schedule, with_defaults
    from twin.experiments.identification import play_schedule

    name = RIG_LOG if chamber is None else f"timeseries_chamber{chamber}.csv"
    chamber = cfg.experiment.chamber if chamber is None else chamber
    sched_args = argparse.Namespace(excitation="cycle", cycles=args.cycles, chamber=chamber,
                                    dt=cfg.sim.control_period_s)  # fmt: skip
    schedule = build_schedule(with_defaults(sched_args))
    if not args.json:
        progress(
            f"recording {args.cycles} inflate-hold-deflate cycles of chamber {chamber} on the rig"
            f" {args.rig} ({len(schedule) * schedule.dt:.0f} s)"
        )
    plant, session, _ = open_plant(args, cfg, folder, chamber)
    with session:  # streamed to rig_stream.csv; exhaust-all and a closed port whatever happens
        record = play_schedule(plant, schedule)
    record.meta["plant"] = f"rig {args.rig}"
    return record.write_csv(folder / name)


def _table(js: dict[str, Any]) -> str:
    lines = [
        f"{'parameter (SI)':<42} {'initial':>11} {'value':>11} {'std':>10} {'robust':>10}"
        f"  {'95 % interval (structure included)':<26} determined"
    ]
    for key, p in js["parameters"].items():
        std = "-" if p["std"] is None else f"{p['std']:.3g}"
        rob = "-" if p.get("std_robust") is None else f"{p['std_robust']:.3g}"
        iv = p.get("interval_95")
        ivs = "-" if not iv else f"{iv[0]:.4g} .. {iv[1]:.4g}"
        flag = "yes" if p["determined"] else "NO (only a combination / std > scale)"
        lines.append(
            f"{key:<42} {p['initial']:>11.4g} {p['value']:>11.4g} {std:>10} {rob:>10}"
            f"  {ivs:<26} {flag}"
        )
    unc = js.get("uncertainty", {})
    if unc:
        lines.append(f"std: {unc['std']}; robust: {unc['std_robust']} (G = {unc['blocks']});"
                     f" interval: {unc.get('interval_95', '')}")  # fmt: skip
    lines.append(
        f"validation (held-out cycles), free run: calibrated {js['fit_free_run_val_pct']:.1f} %,"
        f" nominal {js['fit_nominal_val_pct']:.1f} %"
    )
    return "\n".join(lines)


def _chambers(text: str | None) -> list[int] | None:
    """``--chambers``: ``all``, ``0-5`` or ``0,2,4`` -> chamber list (None: not given)."""
    if text is None:
        return None
    t = text.strip()
    try:
        if t == "all":
            out = list(range(6))
        elif "-" in t:
            a, b = (int(x) for x in t.split("-", 1))
            out = list(range(a, b + 1))
        else:
            out = [int(x) for x in t.split(",") if x.strip()]
    except ValueError:
        out = []
    if not out or any(not 0 <= c <= 5 for c in out) or len(set(out)) != len(out):
        raise _error(f"--chambers = {text!r}; allowed: all, A-B or a list of distinct 0..5")
    return out


def cmd_calibrate(args: argparse.Namespace) -> int:
    """``twin calibrate``: see the module docstring. Exit 0, or 2 with one line for bad input
    (config, rig and file errors go to ``twin.cli.main``'s handler, which prints the same)."""
    from twin.calibration import CalibrationError

    try:
        return _calibrate(args)
    except (_BadInput, CalibrationError) as exc:
        print(f"twin calibrate: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2


def _calibrate(args: argparse.Namespace) -> int:
    from twin.calibration import CalibrationError, calibrate, load_log

    base = config_from_args(args)
    check_calibrate(args)
    cluster = checked_cluster(args)  # a bad address fails before any log is read or recorded
    if args.starts != "auto":
        try:
            args.starts = int(args.starts)
        except ValueError:
            raise _error(f"--starts = {args.starts!r}; allowed: auto or 1..20") from None
        _positive_int("--starts", args.starts, 1, 20)
    _positive_int("--cycles", args.cycles, 2, 100)
    if not 0.1 <= args.fit_fraction <= 0.9:
        raise _error(f"--fit-fraction = {args.fit_fraction}; allowed: 0.1 to 0.9")
    priors = _consider_priors(args)
    try:
        if args.data:
            logs = [load_log(d) for d in args.data]  # check the logs before any folder is made
            folder = new_run_dir("calibrate", args.out)
        else:
            chambers = _chambers(args.chambers)
            folder = new_run_dir("calibrate", args.out)
            if chambers is None:
                logs = [load_log(record_on_rig(args, base, folder))]
            else:  # the six-chamber experiment: each chamber in turn
                logs = [load_log(record_on_rig(args, base, folder, c)) for c in chambers]
        log = logs[0]
        mode = args.replay or ("valves" if log.valves is not None else "pressures")
        quiet = bool(args.json)
        for x in logs:
            if x.jittered and not quiet:  # the rule identify applies; here a note, not a refusal
                say(args, f"{x.meta.get('file', x.name)}: sampling off the {x.dt:g} s grid by up"
                    f" to {x.max_jitter_s * 1e3:.2f} ms (identify needs --resample for it);"
                    " replayed at its logged times")  # fmt: skip
        result = calibrate(
            logs if len(logs) > 1 else log, base, args.params, mode=mode,
            timing=args.command_timing, n_starts=0 if args.starts == "auto" else args.starts,
            seed=args.seed, workers=args.workers, fit_fraction=args.fit_fraction,
            max_nfev=args.max_nfev, consider_priors=priors,
            progress=None if quiet else progress, cluster=cluster,
        )  # fmt: skip
    except CalibrationError as exc:
        raise _error(str(exc)) from None
    if args.structure:
        from twin.calibration.engine import rank_structures

        result.structure_ranking = rank_structures(
            logs if len(logs) > 1 else log, base, args.params, result,
            progress=None if args.json else progress, mode=mode,
            timing=args.command_timing, seed=args.seed, workers=args.workers,
            fit_fraction=args.fit_fraction, max_nfev=args.max_nfev, cluster=cluster,
        )  # fmt: skip
    result.write(folder)
    from twin.figures.calibration import write_calibration_figure

    files = {"config": folder / "config.toml", "calibration": folder / "calibration.json",
             "figure": write_calibration_figure(folder / "calibration.png", result)}  # fmt: skip
    if not args.no_rrd:
        from twin.viz.calibration import record_calibration

        files["recording"] = record_calibration(folder / "calibration.rrd", result)
    js = result.to_json()
    paths = [str(x.meta.get("file", x.name)) for x in logs]
    js["log"] = paths[0] if len(paths) == 1 else paths
    js["mode"] = mode
    js["twin_runs"] = result.counters["twin_runs"]
    js["seconds"] = round(float(result.counters["seconds"]), 2)
    if args.json:
        print_json(js)
        return 0
    say(args, _table(js))  # the warnings went out with the progress lines
    for row in result.structure_ranking:
        fit = row.get("fit_free_run_val_pct")
        say(args, f"  structure {row['candidate']}: "
            + (f"held-out fit {fit:.1f} %, {row['twin_runs']} twin runs" if fit is not None
               else row.get("error", "")))  # fmt: skip
    parts = result.latency_parts()
    if parts is not None and not logs[0].clock_is_exact:  # a board's clock: a rig's log
        say(args, f"sensor.latency_s {parts['latency_s']:.4f} s = {parts['before_age_s']:.4f} s"
            " before the sample reached the board (the sensor's delay and its link) +"
            f" {parts['sample_age_median_s']:.4f} s median sample age on the board (the"
            " sensor's phase against the board's period: it differs from run to run)")  # fmt: skip
    lat = result.latency_written_s
    if lat is not None and not math.isclose(lat, result.values["sensor.latency_s"]):
        say(args, f"sensor.latency_s written as {lat:g} s (whole physics steps) in config.toml")
    say(args, f"{result.counters['twin_runs']} twin runs, {js['seconds']:.1f} s")
    say(args, "wrote " + ", ".join(str(p) for p in files.values()))
    say(args, f"next: twin simulate --config {files['config']}")
    return 0


def _consider_priors(args: argparse.Namespace):
    """``--consider-*``: the robust interval's consider priors, checked (one line naming the
    flag, its value and the allowed range)."""
    from twin.physics.consider import FLAGS, ConsiderPriors, flag_error

    kw: dict[str, object] = {}
    for flag, name, to_si, _unit in FLAGS:
        value = getattr(args, flag[2:].replace("-", "_"))
        if value is None:
            continue
        msg = flag_error(flag, value)
        if msg:
            raise _error(msg)
        kw[name] = value * to_si
    kw["segments"] = not args.no_consider_segments
    kw["shear"] = not args.no_consider_shear
    return ConsiderPriors(**kw)  # type: ignore[arg-type]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="sim-to-real: fit the twin's physical parameters to a rig log (or record one)",
        conflict_handler="resolve",  # --seed is the starts' seed here, not the sensor's
    )
    add_config_arguments(p)  # the starting point (--preset/--config/flags)
    src = p.add_argument_group("data").add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--data",
        metavar="LOG.csv",
        action="append",
        help="a softtwin run log (rig or twin); repeat for several logs in one calibration"
        " (e.g. the six-chamber experiment: one log per chamber)",
    )
    src.add_argument(
        "--rig",
        type=port,
        metavar="PORT",
        help="record the paper's cycles on the rig at PORT first",
    )
    g = p.add_argument_group("calibration")
    g.add_argument(
        "--params",
        default=None,
        metavar="KEYS",
        help="section.key,... to fit (default: E, damping, plate mass, inflate and exhaust"
        " conductances, valve delay, sensor latency; with --replay pressures the body and latency)",
    )
    g.add_argument(
        "--replay",
        choices=("valves", "pressures"),
        default=None,
        help="inputs replayed: the logged valve states or the measured pressures (default"
        " valves when the log has valve columns)",
    )
    g.add_argument(
        "--command-timing",
        choices=("log", "period-start"),
        default="log",
        help="when each valve command acted: log = the board's recorded apply times (protocol"
        " v3; a twin log's period starts), refusing a log that lacks them; period-start ="
        " assume the start of each period (default log)",
    )
    g.add_argument(
        "--starts",
        default="auto",
        help="local solves: N, or auto (default: a second and third start only when the first"
        " fits poorly or ends on a bound)",
    )
    g.add_argument("--seed", type=int, default=0, help="seed of the extra start points")
    g.add_argument("--workers", type=workers, default=2, help="processes for the Jacobian (2)")
    add_cluster_arguments(g, batch=False)
    g.add_argument("--max-nfev", type=int, default=30, help="evaluations per start (30)")
    g.add_argument("--fit-fraction", type=float, default=0.7, help="cycles fitted (0.7)")
    g.add_argument("--cycles", type=int, default=10, help="cycles recorded with --rig (10)")
    g.add_argument(
        "--chambers",
        default=None,
        metavar="LIST",
        help="with --rig: record the cycles of each of these chambers in turn (all, 0-5, 0,3)",
    )
    g.add_argument(
        "--structure",
        action="store_true",
        help="also refit with the structures the residual check suggests (twice the segments,"
        " shear, chamber asymmetry, the least determined parameter fixed), ranked by held-out fit",
    )
    _register_consider(p)
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument(
        "--out", type=out_dir, metavar="DIR", help="run folder (default: runs/calibrate-<UTC time>)"
    )
    p.add_argument("--no-rrd", action="store_true", help="do not write calibration.rrd")
    p.set_defaults(handler=cmd_calibrate)


def _register_consider(p: argparse.ArgumentParser) -> None:
    from twin.physics.consider import FLAGS, ConsiderPriors

    g = p.add_argument_group(
        "consider priors of the robust interval (docs/calibration.md; 0 leaves a term out)"
    )
    default = ConsiderPriors()
    md = {f.name: f.metadata for f in dataclasses.fields(ConsiderPriors)}
    for flag, name, to_si, unit in FLAGS:
        g.add_argument(
            flag,
            type=float,
            default=None,
            metavar="X",
            help=(  # argparse %-formats help: the sources' "a few %" must be escaped
                f"{md[name]['help']}, {unit} (default {getattr(default, name) / to_si:g};"
                f" {md[name]['source']})"
            ).replace("%", "%%"),
        )
    g.add_argument(
        "--no-consider-segments",
        action="store_true",
        help="leave out the twice-the-segments term (its twin run)",
    )
    g.add_argument(
        "--no-consider-shear", action="store_true", help="leave out the shear term (its twin run)"
    )
