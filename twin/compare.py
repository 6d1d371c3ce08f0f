"""``twin compare`` (the paper's figure 8) and ``twin sweep`` (figure 7) on the twin.

Every run is the default deactuation (release of the experiment's chamber from its actuation
pressure) of a fresh twin built in a worker process (MuJoCo models are not picklable, configs
are). Controllers are designed on the NOMINAL configuration: the SMC's ARX model is identified
on it, the ZN gains are found on it; ``--perturb`` changes only the plant they run on.
Progress goes to stderr; the table (or ``--json``) to stdout; files to the run folder.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from twin.physics.config import ConfigError, TwinConfig
from twin.runlog import RunRecord

DEG = math.pi / 180.0
# PID output gain of the paper's runs (eq. 17 gives none): 1.2 kPa per rad/s puts the overshoot of
# both of the paper's (k1, k2) pairs near SMC b = 20's, as in figure 8d.
PID_GAIN_PA_PER_RAD_S = 1200.0
PAPER_SMC = {"m": 1.0, "k_bar": 500.0}
PERTURBABLE = {
    "youngs_modulus": ("body", "youngs_modulus_pa"),
    "damping": ("body", "damping_beta_s"),
    "plate_mass": ("body", "plate_mass_kg"),
}
MAX_WORKERS = 2


# ---- configurations -----------------------------------------------------------------------
def parse_perturbation(text: str) -> tuple[str, float]:
    """``name=+-X%`` -> (name, relative change); names from ``PERTURBABLE``."""
    name, sep, value = text.partition("=")
    name = name.strip().replace("-", "_")
    if not sep or name not in PERTURBABLE or not value.strip().endswith("%"):
        raise ConfigError(
            f"--perturb {text!r}; allowed: NAME=+-X% with NAME one of {', '.join(PERTURBABLE)}"
        )
    try:
        rel = float(value.strip()[:-1]) / 100.0
    except ValueError:
        raise ConfigError(f"--perturb {text!r}; allowed: a number before %, e.g. -20%") from None
    if not -1.0 < rel < 10.0 or not math.isfinite(rel):
        raise ConfigError(f"--perturb {text!r} = {rel * 100:g}%; allowed: > -100% and < 1000%")
    return name, rel


def perturbed(cfg: TwinConfig, perturbations: list[tuple[str, float]]) -> TwinConfig:
    """``cfg`` with each named parameter scaled by (1 + relative change)."""
    for name, rel in perturbations:
        section, field = PERTURBABLE[name]
        sec = getattr(cfg, section)
        sec = dataclasses.replace(sec, **{field: getattr(sec, field) * (1.0 + rel)})
        cfg = dataclasses.replace(cfg, **{section: sec})
    return cfg


def with_actuation(cfg: TwinConfig, pressure_pa: float) -> TwinConfig:
    exp = dataclasses.replace(cfg.experiment, actuation_pressure_pa=float(pressure_pa))
    return dataclasses.replace(cfg, experiment=exp)


# ---- workers ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class RunJob:
    """One deactuation: controller ``kind`` with flat SI ``params`` on the plant ``cfg``."""

    label: str
    kind: str  # open, smc, pid
    params: dict[str, Any]
    cfg: TwinConfig  # the plant
    model: Any = None  # ArxModel for the SMC (designed on the nominal twin)


def _identify(cfg: TwinConfig):
    from twin.identify_twin import identify_default_model

    return identify_default_model(cfg)


def _zn(cfg: TwinConfig) -> dict[str, float]:
    from twin.tuning import ultimate_gain_on_twin, ziegler_nichols_on_twin

    zn = ziegler_nichols_on_twin(cfg)
    ult = ultimate_gain_on_twin(cfg)
    gain, k1, k2 = zn.sigma_form()
    return {
        "k1": k1,
        "k2": k2,
        "gain_pa_per_rad_s": gain,
        "ku_pa_per_rad": ult.ku,
        "tu_s": ult.tu_s,
    }


def run_job(job: RunJob) -> RunRecord:
    """Build the controller and a twin of ``job.cfg`` and run the deactuation (worker side)."""
    from twin.commands import build_controller
    from twin.experiment import DeactuationSpec, impedance_reference, run_deactuation
    from twin.physics.body import body_names, geometry_meta
    from twin.physics.twin_plant import TwinPlant

    cfg = job.cfg
    ctrl = build_controller(job.kind, job.params, cfg, job.model)
    plant = TwinPlant(cfg)
    try:
        run = run_deactuation(
            plant,
            ctrl,
            DeactuationSpec.from_config(cfg.experiment),
            record_bodies=True,
            meta={
                "plant": "twin",
                "controller": job.kind,
                "controller_params": job.params,
                "label": job.label,
            },
        )
    finally:
        plant.close()
    run.meta["geometry"] = geometry_meta(cfg)
    run.body_names = body_names(cfg)
    if job.kind == "smc":
        p = job.params
        run.impedance_reference_rad = impedance_reference(run, p["m"], p["b"], p["k_bar"])
    return run


def run_jobs_on_rig(
    jobs: list[RunJob], args: argparse.Namespace, folder: Path, progress=None
) -> dict[str, RunRecord]:
    """The same deactuations, one after the other, on the serial rig at ``args.rig``.

    Each run streams its samples to ``folder/<label>/rig_stream.csv`` as they arrive; a fault or
    Ctrl-C ends that run with all valves exhausted and the log marked aborted (and stops here).
    """
    from twin.commands import build_controller, open_plant
    from twin.experiment import DeactuationSpec, run_deactuation

    out: dict[str, RunRecord] = {}
    for job in jobs:
        sub = folder / job.label
        sub.mkdir(parents=True, exist_ok=True)
        ctrl = build_controller(job.kind, job.params, job.cfg, job.model)
        spec = DeactuationSpec.from_config(job.cfg.experiment)
        n_pre = round(spec.pre_release_s / job.cfg.sim.control_period_s)  # the release row
        plant, session, name = open_plant(args, job.cfg, sub, spec.chamber, n_pre)
        with session:
            out[job.label] = run_deactuation(
                plant, ctrl, spec,
                meta={"plant": name, "controller": job.kind, "controller_params": job.params,
                      "label": job.label},
            )  # fmt: skip
        if progress:
            progress(f"  done on the rig: {job.label}")
    return out


def _check_finite(label: str, run: RunRecord, supply_pa: float) -> None:
    if not (np.all(np.isfinite(run.signed_angle_rad)) and np.all(np.isfinite(run.pressure_pa))):
        raise RuntimeError(f"run {label!r} produced NaN; allowed: finite angles and pressures")
    lo, hi = float(run.pressure_pa.min()), float(run.pressure_pa.max())
    if lo < -1e-6 or hi > supply_pa + 1e-6:
        raise RuntimeError(f"run {label!r} pressures {lo:g}..{hi:g} Pa; allowed: 0..{supply_pa:g}")


def run_all(jobs: list[RunJob], progress=None, workers: int = MAX_WORKERS) -> dict[str, RunRecord]:
    """Run ``jobs`` on up to ``workers`` processes; results keyed by label, in job order."""
    out: dict[str, RunRecord] = {}
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            out[job.label] = run_job(job)
            if progress:
                progress(f"  done: {job.label}")
        return out
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [(job, pool.submit(run_job, job)) for job in jobs]
        for job, fut in futures:
            out[job.label] = fut.result()
            if progress:
                progress(f"  done: {job.label}")
    return out


def design(
    cfg_nominal: TwinConfig,
    need_model: bool,
    need_zn: bool,
    progress=None,
    workers: int = MAX_WORKERS,
) -> tuple[Any, dict[str, float] | None]:
    """SMC model and ZN gains on the nominal twin (both at once on two processes)."""
    if progress and (need_model or need_zn):
        progress(
            "designing on the nominal twin: "
            + " and ".join(
                x
                for x, n in (("ARX identification", need_model), ("Ziegler-Nichols", need_zn))
                if n
            )
        )
    if need_model and need_zn and workers > 1:
        with ProcessPoolExecutor(max_workers=2) as pool:
            fm, fz = pool.submit(_identify, cfg_nominal), pool.submit(_zn, cfg_nominal)
            return fm.result(), fz.result()
    return (_identify(cfg_nominal) if need_model else None, _zn(cfg_nominal) if need_zn else None)


# ---- the two experiments ------------------------------------------------------------------
def compare_jobs(
    cfg_nominal: TwinConfig,
    cfg_plant: TwinConfig,
    model,
    zn: dict[str, float],
    pid_gain: float = PID_GAIN_PA_PER_RAD_S,
    smc_extra: dict[str, Any] | None = None,
) -> list[RunJob]:
    """Figure 8: open loop, SMC b = 20 and 25, PID (1, 1.5), (1.5, 0.5) and ZN, one plant.

    ``smc_extra``: further SMC parameters (e.g. ``{"gain_ratio": 0.3}``) for both SMC runs.
    """
    zn_pid = {k: zn[k] for k in ("k1", "k2", "gain_pa_per_rad_s")}
    smc = {**PAPER_SMC, **(smc_extra or {})}
    return [
        RunJob("open", "open", {}, cfg_plant),
        RunJob("smc_b20", "smc", {**smc, "b": 20.0}, cfg_plant, model),
        RunJob("smc_b25", "smc", {**smc, "b": 25.0}, cfg_plant, model),
        RunJob(
            "pid_k1_1_k2_1.5",
            "pid",
            {"k1": 1.0, "k2": 1.5, "gain_pa_per_rad_s": pid_gain},
            cfg_plant,
        ),
        RunJob(
            "pid_k1_1.5_k2_0.5",
            "pid",
            {"k1": 1.5, "k2": 0.5, "gain_pa_per_rad_s": pid_gain},
            cfg_plant,
        ),
        RunJob("pid_zn", "pid", zn_pid, cfg_plant),
    ]


def sweep_jobs(
    cfg_nominal: TwinConfig,
    cfg_plant: TwinConfig,
    param: str,
    values: list[float],
    model,
    base: dict[str, float],
) -> list[RunJob]:
    """Figure 7: the SMC with one impedance parameter varied, or open loop from several
    actuation pressures [Pa] (``param == "initial"``)."""
    if param == "initial":
        return [
            RunJob(f"open_p{v / 1e3:g}kPa", "open", {}, with_actuation(cfg_plant, v))
            for v in values
        ]
    key = {"m": "m", "b": "b", "k": "k_bar"}[param]
    return [
        RunJob(f"smc_{param}{v:g}", "smc", {**base, key: float(v)}, cfg_plant, model)
        for v in values
    ]


def metrics_of(runs: dict[str, RunRecord]) -> dict[str, dict[str, Any]]:
    from twin.metrics import deactuation_metrics

    return {
        k: deactuation_metrics(r.t_s, r.signed_angle_rad, r.release_index) for k, r in runs.items()
    }


# ---- outputs ------------------------------------------------------------------------------
def write_figure(
    path: Path, runs: dict[str, RunRecord], metrics: dict[str, dict[str, Any]], title: str
) -> Path:
    """Responses [deg] over time after release and their angle histograms (figure 8 style)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from twin.metrics import HISTOGRAM_EDGES_DEG

    fig, (ax, axh) = plt.subplots(1, 2, figsize=(12, 4.5), gridspec_kw={"width_ratios": [2, 1]})
    centers = 0.5 * (HISTOGRAM_EDGES_DEG[1:] + HISTOGRAM_EDGES_DEG[:-1])
    width = 1.0 / (len(runs) + 1)
    for i, (name, r) in enumerate(runs.items()):
        k0 = r.release_index
        t = r.t_s[k0:] - r.t_s[k0]
        (line,) = ax.plot(t, r.signed_angle_rad[k0:] / DEG, label=name)
        ref = getattr(r, "impedance_reference_rad", None)
        if ref is not None:
            ax.plot(t, ref[k0:] / DEG, ls=":", color=line.get_color(), lw=1)
        axh.bar(
            centers - 0.5 + (i + 0.5) * width,
            metrics[name]["histogram_counts"],
            width,
            color=line.get_color(),
            label=name,
        )
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("time after release [s] (dotted: impedance target of the SMC runs)")
    ax.set_ylabel("bending angle [deg]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    axh.set_xlabel("angle [deg] (1 deg bins)")
    axh.set_ylabel("samples")
    axh.set_xlim(-10, 10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_folder(
    folder: Path,
    runs: dict[str, RunRecord],
    metrics: dict[str, dict[str, Any]],
    info: dict[str, Any],
    cfg: TwinConfig,
    rrd: bool,
) -> None:
    from twin.runlog import write_json

    folder.mkdir(parents=True, exist_ok=True)
    for name, r in runs.items():
        r.write_csv(folder / f"{name}.csv")
    write_json(folder / "metrics.json", {**info, "metrics": metrics})
    (folder / "config.toml").write_text(cfg.to_toml())
    if rrd:
        from twin import viz

        viz.record_runs(folder / "run.rrd", runs)


def format_table(metrics: dict[str, dict[str, Any]]) -> str:
    from twin.metrics import HISTOGRAM_EDGES_DEG, format_metrics_table

    lines = [
        format_metrics_table(metrics),
        "",
        f"histogram_counts (deg bins {HISTOGRAM_EDGES_DEG[0]:g}..{HISTOGRAM_EDGES_DEG[-1]:g}):",
    ]
    width = max(len(k) for k in metrics)
    for name, mt in metrics.items():
        lines.append(f"{name.ljust(width)}  " + " ".join(f"{c:3d}" for c in mt["histogram_counts"]))
    return "\n".join(lines)


# ---- commands -----------------------------------------------------------------------------
def _progress(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _finish(args, kind: str, runs, cfg_plant, info, title) -> int:
    from twin.cli import print_json
    from twin.runfolder import new_run_dir

    supply = cfg_plant.pneumatics.supply_pressure_pa
    for label, r in runs.items():
        _check_finite(label, r, supply)
    metrics = metrics_of(runs)
    folder = new_run_dir(kind, args.out)
    info = {**info, "run_folder": str(folder), "figure": str(folder / f"{kind}.png")}
    write_folder(folder, runs, metrics, info, cfg_plant, rrd=not args.no_rrd)
    write_figure(folder / f"{kind}.png", runs, metrics, title)
    if args.json:
        print_json({**info, "metrics": metrics})
    else:
        print(format_table(metrics))
        print(f"run folder: {folder}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from twin.cli_config import config_from_args

    t0 = time.perf_counter()
    nominal = config_from_args(args)
    perturbs = [parse_perturbation(p) for p in (args.perturb or [])]
    plant_cfg = perturbed(nominal, perturbs)
    if args.model:
        from controllers.arx_model import ArxModel

        model = ArxModel.load(args.model)
        _, zn = design(nominal, False, True, _progress)
    else:
        model, zn = design(nominal, True, True, _progress)
    assert zn is not None
    _progress(
        f"ZN on the nominal twin: Ku = {zn['ku_pa_per_rad'] * DEG / 1e3:.3g} kPa/deg,"
        f" Tu = {zn['tu_s']:.3g} s"
    )
    _progress(
        "running 6 deactuations" + (f" on the perturbed twin {args.perturb}" if perturbs else "")
    )
    extra = {"gain_ratio": args.gain_ratio} if args.gain_ratio is not None else None
    jobs = compare_jobs(nominal, plant_cfg, model, zn, smc_extra=extra)
    if args.rig:
        from twin.runfolder import new_run_dir

        args.out = str(new_run_dir("compare", args.out))
        runs = run_jobs_on_rig(jobs, args, Path(args.out), _progress)
    else:
        runs = run_all(jobs, _progress)
    info = {
        "command": "compare",
        "plant": f"rig {args.rig}" if args.rig else "twin",
        "perturb": {n: r for n, r in perturbs},
        "zn": zn,
        "pid_gain_pa_per_rad_s": PID_GAIN_PA_PER_RAD_S,
        "smc_model": {"A": model.A.tolist(), "B": model.B.tolist()},
        "wall_time_s": time.perf_counter() - t0,
    }
    title = "deactuation: figure 8" + (
        f" (perturbed: {', '.join(args.perturb)})" if perturbs else ""
    )
    return _finish(args, "compare", runs, plant_cfg, info, title)


def cmd_sweep(args: argparse.Namespace) -> int:
    from twin.cli_config import config_from_args

    t0 = time.perf_counter()
    nominal = config_from_args(args)
    plant_cfg = perturbed(nominal, [parse_perturbation(p) for p in (args.perturb or [])])
    values = [float(v) for v in args.values]
    if not values or not all(math.isfinite(v) and v >= 0 for v in values):
        raise ConfigError(f"--values {args.values}; allowed: one or more finite numbers >= 0")
    if args.param == "initial":
        sup = plant_cfg.pneumatics.supply_pressure_pa
        values = [v * 1e3 for v in values]  # kPa on the command line
        if not all(0 < v <= sup for v in values):
            raise ConfigError(
                f"--values {args.values} kPa; allowed: > 0 and <= the supply {sup / 1e3:g} kPa"
            )
        model = None
    else:
        model, _ = design(nominal, True, False, _progress)
    base = {"m": args.m, "b": args.b, "k_bar": args.k}
    _progress(f"running {len(values)} deactuations, {args.param} = {args.values}")
    runs = run_all(sweep_jobs(nominal, plant_cfg, args.param, values, model, base), _progress)
    info = {
        "command": "sweep",
        "param": args.param,
        "values": values,
        "base": base,
        "wall_time_s": time.perf_counter() - t0,
    }
    title = f"deactuation: figure 7, {args.param} varied"
    return _finish(args, "sweep", runs, plant_cfg, info, title)


def register(sub, add_config_arguments, _add_controller_arguments, add_output_arguments) -> None:
    p = sub.add_parser(
        "compare", help="figure 8: open loop, SMC and PID on one twin", conflict_handler="resolve"
    )
    add_config_arguments(p)
    add_output_arguments(p)
    p.add_argument(
        "--perturb",
        action="append",
        metavar="NAME=+-X%",
        help="run on a perturbed twin (controllers designed on the nominal one):"
        f" {', '.join(PERTURBABLE)}; repeatable",
    )
    p.add_argument("--rig", metavar="PORT", help="run the same controllers on the rig at PORT")
    p.add_argument(
        "--gain-ratio",
        type=float,
        default=None,
        metavar="A",
        help="SMC switching gain ratio G/delta in [0, 1) (default 0.8: closest tracking"
        " of the nominal twin; 0.3 stays robust on a perturbed one)",
    )
    p.add_argument(
        "--model",
        metavar="ARX.json",
        help="ARX model for the SMC (default: identified on the nominal twin)",
    )
    p.set_defaults(handler=cmd_compare)

    s = sub.add_parser(
        "sweep",
        help="figure 7: one impedance parameter (or the initial actuation) varied",
        conflict_handler="resolve",
    )
    add_config_arguments(s)
    add_output_arguments(s)
    s.add_argument(
        "--param",
        required=True,
        choices=("m", "b", "k", "initial"),
        help="m, b, k (impedance, SMC) or initial (open loop, actuation pressure)",
    )
    s.add_argument(
        "--values",
        required=True,
        nargs="+",
        metavar="V",
        help="values of the parameter (initial: actuation pressures in kPa)",
    )
    s.add_argument("--m", type=float, default=1.0, help="impedance m of the other runs (1)")
    s.add_argument("--b", type=float, default=20.0, help="impedance b [1/s] (20)")
    s.add_argument("--k", type=float, default=500.0, help="impedance k_bar [1/s^2] (500)")
    s.add_argument(
        "--perturb",
        action="append",
        metavar="NAME=+-X%",
        help="run on a perturbed twin (SMC model from the nominal one)",
    )
    s.set_defaults(handler=cmd_sweep)


def run_benchmarks() -> list[dict]:
    """Wall time of a full ``twin compare --no-rrd --json`` (cold process, target < 10 s)."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "twin.cli", "compare", "--no-rrd", "--json", "--out", tmp],
            check=True,
            capture_output=True,
        )
        wall = time.perf_counter() - t0
    return [
        {
            "name": "twin compare (6 runs, ARX + ZN design, 2 workers)",
            "value": wall,
            "unit": "s",
            "note": "cold process, --no-rrd; target < 10 s",
        }
    ]
