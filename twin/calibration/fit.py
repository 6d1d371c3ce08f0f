"""Bounded nonlinear least squares of twin replays against a log.

Residual (fit part of the log only, samples 0..split-1):

    r = [ (theta_twin - theta_log) / std(theta_log),  (p_twin - p_log) / std(p_log) per chamber ]

The pressure channel (valves mode, when the log has pressures) is what separates the valve delay
from the sensor latency: both shift the angle alike (the plant is time-invariant), only the
valve delay shifts the pressure.

``scipy.optimize.least_squares`` (trust-region reflective) in normalised coordinates (see
``parameters``), with a Jacobian by forward differences whose columns run in parallel in a
process pool, each worker building its own ``TwinPlant``. The latency column is exact and free
(``ReplayOutput.angle_at``). Twin replays are cached by parameter vector, so a latency-only
change and the point least_squares re-evaluates cost no run. Several starts, deterministic
for a seed.
"""

from __future__ import annotations

import copy
import multiprocessing
import time
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.optimize import least_squares

from twin.calibration.log import CalibrationError, CalibrationLog
from twin.calibration.parameters import LATENCY_KEY, ParamSpec, starts, with_values
from twin.calibration.replay import ReplayInputs, ReplayOutput, replay, replay_config
from twin.physics.config import TwinConfig

Progress = Callable[[str], None]
VERBOSE = 0  # scipy's least_squares verbosity (debugging)
FD_STEP = 1e-3  # forward-difference step in normalised coordinates (0.1 % of a log parameter)
# stop when an iteration improves the cost by less than this fraction: a move of one std changes
# 2 cost by about s^2, a fraction ~1 / N of it (N ~ 1e3 residual rows), so 1e-5 is a move of
# ~0.1 std; statistically nothing, and the iterations crawling along a flat valley stop there
FTOL = 1e-5

_WORKER_INPUTS: list[ReplayInputs] = []


def _init_worker(inputs: list[ReplayInputs]) -> None:
    global _WORKER_INPUTS
    _WORKER_INPUTS = inputs


def _worker_replay(cfg: TwinConfig, n_periods: int, index: int = 0) -> ReplayOutput:
    return replay(cfg, _WORKER_INPUTS[index], n_periods)


def _replay_part(part: list[tuple[TwinConfig, ReplayInputs, int]]) -> list[ReplayOutput]:
    """A Ray task: the replays of ``part`` (its inputs travel with it)."""
    return [replay(cfg, inputs, n) for cfg, inputs, n in part]


def _replays(rp: Replayer, cfgs: list[TwinConfig], n_periods: int) -> list[ReplayOutput]:
    """``cfgs`` replayed here, on the pool, or one per task on ``rp``'s Ray cluster (alike)."""
    if len(cfgs) == 1 or (rp._pool is None and not rp.cluster):
        return [replay(c, rp.inputs, n_periods) for c in cfgs]
    if rp.cluster:
        from twin.experiments.cluster import map_chunks

        parts = [[(c, rp.inputs, n_periods)] for c in cfgs]
        return [out for part in map_chunks(_replay_part, parts, 1, rp.cluster) for out in part]
    futs = [rp._pool.submit(_worker_replay, c, n_periods, rp.index) for c in cfgs]
    return [f.result() for f in futs]


def make_pool(inputs: list[ReplayInputs], workers: int) -> Executor | None:
    """A process pool whose workers hold every log's inputs (None for one worker)."""
    if workers <= 1:
        return None
    # fork: workers start in milliseconds and need no __main__ guard in the caller
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    return ProcessPoolExecutor(
        workers, mp_context=ctx, initializer=_init_worker, initargs=(inputs,)
    )


@dataclass
class Counters:
    twin_runs: int = 0  # TwinPlant replays
    periods: int = 0  # control periods simulated in them
    residual_calls: int = 0
    jacobian_calls: int = 0
    seconds: float = 0.0


class Replayer:
    """Replays of one log for parameter vectors, cached, on a process pool of ``workers``."""

    def __init__(
        self,
        log: CalibrationLog,
        inputs: ReplayInputs,
        base: TwinConfig,
        workers: int = 2,
        *,
        pool: Executor | None = None,
        index: int = 0,
        counters: Counters | None = None,
        cluster: str | None = None,
    ) -> None:
        self.log, self.inputs = log, inputs
        self.base = replay_config(base, log.dt)
        self.workers = max(1, int(workers))
        self.counters = counters or Counters()
        self.index = index  # this log's place in the pool workers' inputs
        self.cluster = cluster  # a Ray address: replays there, no local pool
        self._cache: dict[tuple, ReplayOutput] = {}
        self._own_pool = pool is None
        workers_here = 1 if cluster else self.workers
        self._pool = make_pool([inputs], workers_here) if pool is None else pool

    def close(self, wait: bool = True) -> None:
        """End the pool this replayer made; ``wait=False`` drops the replays not started."""
        if self._pool is not None and self._own_pool:
            self._pool.shutdown(wait=wait, cancel_futures=True)
        self._pool = None

    def __enter__(self) -> Replayer:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(wait=exc_type is None)

    def config(self, values: dict[str, float]) -> TwinConfig:
        return with_values(self.base, values)

    def run_many(self, points: list[dict[str, float]], n_periods: int) -> list[ReplayOutput]:
        """Replays for ``points`` ({key: SI value}, latency excluded), in parallel, cached."""
        keys = [(tuple(sorted(p.items())), n_periods) for p in points]
        todo = {k: p for k, p in zip(keys, points, strict=True) if k not in self._cache}
        if todo:
            cfgs = {k: self.config(p) for k, p in todo.items()}
            outs = _replays(self, list(cfgs.values()), n_periods)
            for k, out in zip(cfgs, outs, strict=True):
                self._cache[k] = out
            self.counters.twin_runs += len(cfgs)
            self.counters.periods += len(cfgs) * n_periods
        return [self._cache[k] for k in keys]


BLOCK_S = 0.5  # block length where the log has no valve changes to cut it into phases [s]


def phase_blocks(log: CalibrationLog) -> np.ndarray:
    """(N,) block id of each sample: a new block at every change of the driven chambers'
    valve states (the phases of each cycle), else every ``BLOCK_S``."""
    driven = log.driven_chambers() if log.valves is not None else []
    if log.valves is not None and driven:
        v = log.valves[:, driven]
        return np.concatenate(([0], np.cumsum(np.any(v[1:] != v[:-1], axis=1))))
    return np.arange(len(log)) // max(1, round(BLOCK_S / log.dt))


def run_configs(rp: Replayer, cfgs: list[TwinConfig], n_periods: int) -> list[ReplayOutput]:
    """Replays of whole replay configs (``Replayer.config`` edited), in parallel, uncached."""
    outs = _replays(rp, cfgs, n_periods)
    rp.counters.twin_runs += len(cfgs)
    rp.counters.periods += len(cfgs) * n_periods
    return outs


@dataclass
class FitResult:
    z: np.ndarray  # normalised optimum
    values: dict[str, float]  # SI optimum
    cost: float  # 0.5 ||r||^2 at the optimum
    residual: np.ndarray  # r at the optimum
    jacobian: np.ndarray  # dr/dz at the optimum
    channels: np.ndarray  # channel index of each residual row (0 = angle, 1.. = pressures)
    channel_names: list[str]
    starts: list[dict] = field(default_factory=list)  # per start: z0, cost, nfev, status
    blocks: np.ndarray | None = None  # phase block of each fit sample (robust covariance)


class Objective:
    """Residual and Jacobian in normalised coordinates on the fit part of the log."""

    def __init__(
        self,
        replayer: Replayer,
        specs: list[ParamSpec],
        split: int,
        use_pressure: bool = True,
        use_perp: bool = False,
    ) -> None:
        log = replayer.log
        self.rp, self.specs, self.split = replayer, specs, int(split)
        self.progress: Progress | None = None
        # stale samples (the rig repeated an old reading) carry no information: left out
        self.rows = np.flatnonzero(log.valid[: self.split])
        self.t = log.angle_t[self.rows]  # when each angle was measured (board's age)
        self.y = log.angle_rad[self.rows]
        self.y_scale = float(np.std(self.y)) or 1.0
        self.pressure_chambers: list[int] = []
        if use_pressure and replayer.inputs.mode == "valves" and log.pressure_pa is not None:
            p = log.pressure_pa[self.rows]
            self.pressure_chambers = [
                c for c in log.driven_chambers() if np.all(np.isfinite(p[:, c]))
            ]
        self.p = None if log.pressure_pa is None else log.pressure_pa[self.rows]
        self.p_scale = {
            c: float(np.std(self.p[:, c])) or 1.0 for c in self.pressure_chambers
        }  # fmt: skip
        self.i_lat = next((i for i, s in enumerate(specs) if s.key == LATENCY_KEY), None)
        # the off-plane bend (what chamber asymmetry makes), scaled like the angle
        self.perp = log.perp_rad[self.rows] if use_perp and log.perp_rad is not None else None
        n = self.rows.size
        names = ["angle"] + (["perp"] if self.perp is not None else [])
        self.channel_names = names + [f"p{c}" for c in self.pressure_chambers]
        self.channels = np.repeat(np.arange(len(self.channel_names)), n)
        # clusters of the robust covariance: the phase block of each residual row
        self.blocks = np.tile(phase_blocks(log)[self.rows], len(self.channel_names))

    def values(self, z: np.ndarray) -> dict[str, float]:
        return {s.key: s.to_value(float(zi)) for s, zi in zip(self.specs, z, strict=True)}

    def _twin_point(self, z: np.ndarray) -> dict[str, float]:
        v = self.values(z)
        v.pop(LATENCY_KEY, None)
        return v

    def _latency(self, z: np.ndarray) -> float:
        return 0.0 if self.i_lat is None else self.specs[self.i_lat].to_value(float(z[self.i_lat]))

    def _residual(self, out: ReplayOutput, latency: float) -> tuple[np.ndarray, np.ndarray]:
        """(r, dr/dlatency) from one replay."""
        y_hat, dy = out.angle_at(self.t, latency)
        parts = [(y_hat - self.y) / self.y_scale]
        dparts = [dy / self.y_scale]
        if self.perp is not None:
            q_hat, dq = out.perp_at(self.t, latency)
            parts.append((q_hat - self.perp) / self.y_scale)
            dparts.append(dq / self.y_scale)
        for c in self.pressure_chambers:
            parts.append((out.pressure_pa[self.rows, c] - self.p[:, c]) / self.p_scale[c])
            dparts.append(np.zeros(self.rows.size))
        return np.concatenate(parts), np.concatenate(dparts)

    def residual(self, z: np.ndarray) -> np.ndarray:
        self.rp.counters.residual_calls += 1
        (out,) = self.rp.run_many([self._twin_point(z)], self.split - 1)
        return self._residual(out, self._latency(z))[0]

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        """Forward differences (columns in parallel); the latency column analytically."""
        self.rp.counters.jacobian_calls += 1
        lo = np.array([s.z_bounds[0] for s in self.specs])
        hi = np.array([s.z_bounds[1] for s in self.specs])
        cols = [i for i in range(len(self.specs)) if i != self.i_lat]
        steps = {i: (FD_STEP if z[i] + FD_STEP <= hi[i] else -FD_STEP) for i in cols}
        points = [self._twin_point(z)]
        for i in cols:
            zi = z.copy()
            zi[i] = min(max(z[i] + steps[i], lo[i]), hi[i])
            points.append(self._twin_point(zi))
        outs = self.rp.run_many(points, self.split - 1)
        lat = self._latency(z)
        r0, dr_lat = self._residual(outs[0], lat)
        jac = np.empty((r0.size, len(self.specs)))
        for j, i in enumerate(cols):
            jac[:, i] = (self._residual(outs[j + 1], lat)[0] - r0) / steps[i]
        if self.i_lat is not None:
            jac[:, self.i_lat] = dr_lat * self.specs[self.i_lat].dvalue_dz(float(z[self.i_lat]))
        if self.progress:
            c = self.rp.counters
            self.progress(
                f"  Jacobian {c.jacobian_calls}: cost {0.5 * float(r0 @ r0):.5g},"
                f" {c.twin_runs} twin runs"
            )
        return jac


class MultiObjective:
    """Several logs (each its own ``Objective``) fitted with one parameter vector: residuals
    and Jacobians stacked, channels and blocks numbered apart."""

    def __init__(self, parts: list[Objective]) -> None:
        self.parts = parts
        self.specs = parts[0].specs
        self.rp = parts[0].rp  # counters are shared; config() is the same for every log
        self.progress: Progress | None = None
        self.channel_names, chans, blocks = [], [], []
        for k, o in enumerate(parts):
            chans.append(o.channels + len(self.channel_names))
            self.channel_names += [f"{o.rp.log.name}:{c}" for c in o.channel_names]
            blocks.append(o.blocks + (max(b.max() for b in blocks) + 1 if blocks else 0))
            del k
        self.channels = np.concatenate(chans)
        self.blocks = np.concatenate(blocks)

    def values(self, z: np.ndarray) -> dict[str, float]:
        return self.parts[0].values(z)

    def residual(self, z: np.ndarray) -> np.ndarray:
        return np.concatenate([o.residual(z) for o in self.parts])

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        for o in self.parts:
            o.progress = None
        jac = np.vstack([o.jacobian(z) for o in self.parts])
        if self.progress:
            c = self.rp.counters
            self.progress(f"  Jacobian {c.jacobian_calls}: {c.twin_runs} twin runs")
        return jac


SOLVERS = ("scipy", "mujoco")


def _solve(objective: Objective | MultiObjective, z0, lo, hi, max_nfev: int, solver: str) -> dict:
    """One local solve from ``z0``: {"x", "cost", "nfev", "status", "message"}."""
    if solver == "mujoco":
        from mujoco import minimize

        def residual(z: np.ndarray) -> np.ndarray:  # (p, k) -> (m, k)
            cols = [objective.residual(z[:, j]) for j in range(z.shape[1])]
            return np.stack(cols, axis=1)

        x, trace = minimize.least_squares(
            z0, residual, bounds=(lo, hi),
            jacobian=lambda z, _r: objective.jacobian(z[:, 0]),
            xtol=1e-5, max_iter=max_nfev, verbose=minimize.Verbosity.SILENT,
        )  # fmt: skip
        cost = 0.5 * float(np.sum(objective.residual(x) ** 2))
        return {"x": np.asarray(x).ravel(), "cost": cost, "nfev": len(trace), "status": 0,
                "message": "mujoco.minimize.least_squares"}  # fmt: skip
    res = least_squares(
        objective.residual,
        z0,
        jac=objective.jacobian,
        bounds=(lo, hi),
        method="trf",
        x_scale=1.0,
        ftol=FTOL,
        xtol=1e-5,
        gtol=1e-8,
        max_nfev=max_nfev,
        verbose=VERBOSE,
    )
    return {"x": res.x, "cost": float(res.cost), "nfev": int(res.nfev),
            "status": int(res.status), "message": str(res.message)}  # fmt: skip


def _solve_part(part: list) -> list[tuple[dict, dict]]:
    """A Ray task: local solves (their Jacobians' replays tasks too), with what they counted."""
    out = []
    for objective, z0, lo, hi, max_nfev, solver in part:
        before = asdict(objective.rp.counters)
        res = _solve(objective, z0, lo, hi, max_nfev, solver)
        out.append((res, {k: v - before[k] for k, v in asdict(objective.rp.counters).items()}))
    return out


def _solve_on_cluster(objective, zs, lo, hi, max_nfev: int, solver: str):
    """Each start of ``zs`` a task on ``objective``'s Ray cluster, all at once (a start's points
    depend on its own alone; each has its own cache of replays); None without a cluster."""
    if not objective.rp.cluster or len(zs) < 2:
        return None
    from twin.experiments.cluster import map_chunks

    quiet = copy.copy(objective)
    quiet.progress = None  # a task's Jacobian lines would stay on its worker
    parts = [[(quiet, z0, lo, hi, max_nfev, solver)] for z0 in zs]
    return map_chunks(_solve_part, parts, 1, objective.rp.cluster)


AUTO_STARTS = 3  # most starts ``n_starts = 0`` (auto) makes
AUTO_FIT_PCT = 90.0  # auto: one start is enough when its fit (all channels) reaches this


def _converged_well(res: dict, lo: np.ndarray, hi: np.ndarray, n_res: int) -> bool:
    """A start whose fit over all (unit-variance) channels reaches ``AUTO_FIT_PCT`` and whose
    optimum is off every bound (trust-region reflective stalls on a bound it started near)."""
    fit_pct = 100.0 * (1.0 - np.sqrt(2.0 * res["cost"] / max(n_res, 1)))
    x = np.asarray(res["x"], dtype=float)
    margin = 1e-3 * (hi - lo)
    return bool(fit_pct >= AUTO_FIT_PCT and np.all(x > lo + margin) and np.all(x < hi - margin))


def fit(
    objective: Objective | MultiObjective,
    n_starts: int = 3,
    seed: int = 0,
    max_nfev: int = 30,
    progress: Progress | None = None,
    solver: str = "scipy",
) -> FitResult:
    """Least squares from ``n_starts`` start points; the lowest cost wins (``n_starts = 0``:
    auto, a second and third start only when the first fits poorly or ends on a bound).
    ``solver``: scipy's
    ``least_squares`` (trust-region reflective) or ``mujoco.minimize.least_squares`` (for the
    comparison in docs/calibration.md), both with :meth:`Objective.jacobian`."""
    if solver not in SOLVERS:
        raise CalibrationError(f"solver = {solver!r}; allowed: {', '.join(SOLVERS)}")
    specs = objective.specs
    lo = np.array([s.z_bounds[0] for s in specs])
    hi = np.array([s.z_bounds[1] for s in specs])
    objective.progress = progress
    best: dict | None = None
    log_starts = []
    t0 = time.perf_counter()
    auto = n_starts == 0
    planned = AUTO_STARTS if auto else n_starts
    zs = list(starts(specs, planned, seed))
    solved = _solve_on_cluster(objective, zs, lo, hi, max_nfev, solver) if not auto else None
    for k, z0 in enumerate(zs):
        if auto and best is not None and _converged_well(best, lo, hi, objective.channels.size):
            break
        if solved is None:
            res = _solve(objective, z0, lo, hi, max_nfev, solver)
        else:  # that start's task on the cluster: its result; its replays counted here
            ((res, used),) = next(solved)
            for key, v in used.items():
                setattr(objective.rp.counters, key, getattr(objective.rp.counters, key) + v)
        log_starts.append(
            {"start": k, "z0": z0.tolist(), **{a: b for a, b in res.items() if a != "x"}}
        )
        if progress:
            c = objective.rp.counters
            progress(
                f"start {k + 1}/{planned}: cost {res['cost']:.4g} after {res['nfev']} evaluations"
                f" ({c.twin_runs} twin runs so far, {time.perf_counter() - t0:.1f} s)"
            )
        if best is None or res["cost"] < best["cost"]:
            best = res
    assert best is not None
    x = np.asarray(best["x"], dtype=float)
    # the Jacobian at the optimum (cached replays: the base point at least is reused)
    jac = objective.jacobian(x)
    objective.rp.counters.seconds += time.perf_counter() - t0
    return FitResult(
        z=x.copy(),
        values=objective.values(x),
        cost=float(best["cost"]),
        residual=objective.residual(x),
        jacobian=jac,
        channels=objective.channels,
        channel_names=objective.channel_names,
        starts=log_starts,
        blocks=objective.blocks,
    )
