"""The jobs of ``twin compare`` (the paper's figure 8) and ``twin sweep`` (figure 7) on the twin.

Every run is the default deactuation (release of the experiment's chamber from its actuation
pressure) of a fresh twin built in a worker process (MuJoCo models are not picklable, configs
are). Controllers are designed on the NOMINAL configuration: the SMC's ARX model is identified
on it, the ZN gains are found on it; ``--perturb`` changes only the plant they run on.
``progress`` callbacks get one line of text per step; printing and files are ``twin.cli``'s.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from twin.experiments.cluster import map_chunks, process_pool
from twin.experiments.deactuation import PlantOpener, run_one
from twin.experiments.design import DEFAULT_SMC_VARIANT, ControllerDesign
from twin.experiments.metrics import closed_loop_metrics
from twin.experiments.perturb import ALIASES, Perturbation, parse_perturbation  # noqa: F401
from twin.experiments.perturb import perturbed as _perturbed
from twin.experiments.runlog import RunRecord
from twin.physics.config import TwinConfig

DEG = math.pi / 180.0
# PID output gain of the paper's runs (eq. 17 gives none): 1.2 kPa per rad/s puts the overshoot of
# both of the paper's (k1, k2) pairs near SMC b = 20's, as in figure 8d.
PID_GAIN_PA_PER_RAD_S = 1200.0
PAPER_SMC = {"m": 1.0, "k_bar": 500.0}
PERTURBABLE = ALIASES  # the short names of --perturb (any config key works too)
MAX_WORKERS = 2


# ---- configurations -----------------------------------------------------------------------
def perturbed(cfg: TwinConfig, perturbations: list) -> TwinConfig:
    """``cfg`` with ``perturbations`` applied (``Perturbation`` items or lists of them, as
    ``parse_perturbation`` returns)."""
    flat: list[Perturbation] = []
    for p in perturbations:
        flat.extend(p if isinstance(p, list | tuple) else [p])
    return _perturbed(cfg, flat)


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


def _identify(cfg: TwinConfig, variant: str = DEFAULT_SMC_VARIANT):
    """The SMC model of ``variant``: from the signed command (tracking) or the measured
    pressure (robust, paper)."""
    d = ControllerDesign(cfg)
    return d.signed_command_model() if variant == "tracking" else d.arx_model()


def _zn(cfg: TwinConfig) -> dict[str, float]:
    return ControllerDesign(cfg).zn_summary()


def run_job(
    job: RunJob, opener: PlantOpener | None = None, on_board: bool | None = None
) -> RunRecord:
    """Build the controller and run the deactuation on a plant of ``job.cfg`` from ``opener``
    (default: a twin; a worker process's side). ``on_board``: as ``deactuation.run_one`` (an
    open-loop job has no controller to put on the board)."""
    ctrl = ControllerDesign(job.cfg, model=job.model).controller(job.kind, job.params)
    board = None if on_board is None else on_board and job.kind != "open"
    return run_one(ctrl, job.cfg, kind=job.kind, params=job.params, opener=opener,
                   label=job.label, on_board=board)  # fmt: skip


def check_finite(label: str, run: RunRecord) -> None:
    """A run with NaN, or a gauge pressure below vacuum: RuntimeError (a twin that diverged)."""
    if not (np.all(np.isfinite(run.signed_angle_rad)) and np.all(np.isfinite(run.pressure_pa))):
        raise RuntimeError(f"run {label!r} produced NaN; allowed: finite angles and pressures")
    # a sealed or slowly venting chamber leaves [0, supply] when its volume changes (physical);
    # only a gauge pressure below vacuum is nonsense
    lo = float(run.pressure_pa.min())
    if lo < -101325.0:
        raise RuntimeError(f"run {label!r} gauge pressure {lo:g} Pa; allowed: above vacuum")


def run_all(
    jobs: list[RunJob],
    progress=None,
    workers: int = MAX_WORKERS,
    *,
    opener: PlantOpener | None = None,
    on_board: bool | None = None,
    cluster: str | None = None,
) -> dict[str, RunRecord]:
    """Run ``jobs``; results keyed by label, in job order. On twins (no ``opener``) on up to
    ``workers`` processes, or one job per task on the Ray ``cluster`` (``auto`` or an address:
    ``twin.experiments.cluster``; the same records, each job depending on itself alone); on
    the plants of ``opener`` (the rig) one after the other, a fault ending the run that had it
    (and stopping here)."""
    out: dict[str, RunRecord] = {}
    if opener is not None:
        # every controller designed before the rig moves: a model the SMC refuses is refused
        # before the first run, not after the open loop has run on the rig
        for job in jobs:
            ControllerDesign(job.cfg, model=job.model).controller(job.kind, job.params)
        for job in jobs:
            out[job.label] = run_job(job, opener, on_board)
            if progress:
                progress(f"  done on the rig: {job.label}")
        return out
    parts = [[job] for job in jobs]  # a run is seconds: one per task spreads them widest
    for (job,), (run,) in zip(parts, map_chunks(_run_jobs, parts, workers, cluster), strict=True):
        out[job.label] = run
        if progress:
            progress(f"  done: {job.label}")
    return out


def _run_jobs(jobs: list[RunJob]) -> list[RunRecord]:
    return [run_job(job) for job in jobs]


def design(
    cfg_nominal: TwinConfig,
    need_model: bool,
    need_zn: bool,
    progress=None,
    workers: int = MAX_WORKERS,
    variant: str = DEFAULT_SMC_VARIANT,
) -> tuple[Any, dict[str, float] | None]:
    """SMC model (the one ``variant`` uses) and ZN gains on the nominal twin (both at once on
    two processes)."""
    if progress and (need_model or need_zn):
        from twin.physics.config import PRESETS

        nominal = cfg_nominal == PRESETS.get(cfg_nominal.name)
        where = "the nominal twin" if nominal else f"the given twin ({cfg_nominal.name!r} changed)"
        progress(
            f"designing on {where}: "
            + " and ".join(
                x
                for x, n in (("ARX identification", need_model), ("Ziegler-Nichols", need_zn))
                if n
            )
        )
    if need_model and need_zn and workers > 1:
        with process_pool(2) as pool:
            fm = pool.submit(_identify, cfg_nominal, variant)
            fz = pool.submit(_zn, cfg_nominal)
            return fm.result(), fz.result()
    return (
        _identify(cfg_nominal, variant) if need_model else None,
        _zn(cfg_nominal) if need_zn else None,
    )


# ---- the two experiments ------------------------------------------------------------------
def compare_jobs(
    cfg_plant: TwinConfig,
    model,
    zn: dict[str, float],
    pid_gain: float = PID_GAIN_PA_PER_RAD_S,
    smc_extra: dict[str, Any] | None = None,
    tuned: dict[str, float] | None = None,
) -> list[RunJob]:
    """Figure 8: open loop, SMC b = 20 and 25, PID (1, 1.5), (1.5, 0.5) and ZN, one plant, and
    the tuned PID (``tuned``: gains of a ``twin tune`` file) as "pid_tuned" if given.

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
    ] + ([RunJob("pid_tuned", "pid", dict(tuned), cfg_plant)] if tuned else [])


def sweep_jobs(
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
    """Per run: the deactuation metrics, the limit-cycle detector and (SMC) the eq. 7 tracking
    error (``twin.experiments.metrics.closed_loop_metrics``)."""
    return {k: closed_loop_metrics(r) for k, r in runs.items()}
