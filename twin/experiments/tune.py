"""``twin tune``: the free gains of a controller tuned by optimisation over perturbed twins.

A careful user tunes the baseline before comparing against it. The PID of eq. 17 has four free
gains: k1 [1/s], k2 [1/s^2], the output gain [Pa / (rad/s)] and the deadband epsilon [rad/s].
They are tuned on a SET of twins, ``twins`` draws of ``twin.experiments.robustness.draw_config``
around the design twin (the nominal twin is the first), every one with the realistic sensor
(``sensor="bluetooth"`` by default: noise, latency and drops of the HC-05 link) and a seed of
its own (``seed``, default 100: not one of the seeds 0-4 the robustness study is judged on).

Objective (lower is better), on the TRUE angle of each twin i against open loop on the same
twin (o)::

    c_i = os_i / os_o + res_i / res_o + settle_i / settle_o + 3 [limit cycle on twin i]
    J   = mean_i c_i + 0.5 max_i c_i

(the ratios make every twin count alike; the max term keeps one bad twin from hiding behind
the mean). The search: a coarse grid over (k1, gain) with k2 and the deadband at mid values,
then Nelder-Mead from the best grid point in scaled coordinates (log of k1, k2, gain and the
deadband, clipped to ``BOUNDS``), at most ``iterations`` objective evaluations. Every
evaluation runs the same twins with the same sensor noise, so J is deterministic.

The result is a JSON file (``write_tuned`` / ``load_tuned``) that ``twin simulate --controller
pid``, ``twin compare`` and ``twin robustness`` take with ``--pid-tuned FILE``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from twin.experiments.design import ControllerDesign
from twin.experiments.robustness import (
    RANGE_SETS,
    draw_config,
    true_angle_run,
    true_metrics,
)
from twin.physics.config import ConfigError, TwinConfig

PID_KEYS = ("k1", "k2", "gain_pa_per_rad_s", "epsilon_rad_s")
# search box of the PID's free gains (SI): wide enough for ZN's and the review's values
BOUNDS = {
    "k1": (0.1, 50.0),  # [1/s]
    "k2": (0.01, 20.0),  # [1/s^2]
    "gain_pa_per_rad_s": (200.0, 50e3),  # [Pa / (rad/s)]
    "epsilon_rad_s": (0.01, 2.0),  # [rad/s]
}
GRID_K1 = (1.0, 4.0, 12.0)
GRID_GAIN = (1500.0, 4000.0, 10000.0)
GRID_MID = {"k2": 0.3, "epsilon_rad_s": 0.3}
LIMIT_CYCLE_PENALTY = 3.0
FORMAT = "softtwin-tuned-controller-1"


def tuning_twins(
    nominal: TwinConfig, twins: int, seed: int, sensor: str = "bluetooth", ranges: str = "default"
) -> list[TwinConfig]:
    """The twins a tuning runs on: the nominal one, then ``twins - 1`` draws (all with
    ``sensor``'s sensor, draws from ``RANGE_SETS[ranges]`` with ``seed``)."""
    if int(twins) != twins or twins < 1:
        raise ConfigError(f"twins = {twins!r}; allowed: an integer >= 1")
    if ranges not in RANGE_SETS:
        raise ConfigError(f"ranges = {ranges!r}; allowed: {', '.join(RANGE_SETS)}")
    first = draw_config(nominal, seed, 0, sensor, {})[0]  # no factors: the nominal plant
    rest = [draw_config(nominal, seed, i, sensor, RANGE_SETS[ranges])[0] for i in range(1, twins)]
    return [first, *rest]


def _cost(row: dict[str, Any], open_row: dict[str, Any]) -> float:
    c = 0.0
    for key in ("overshoot_deg", "residual_deg", "settling_s"):
        c += row[key] / max(open_row[key], 1e-3)
    return c + (LIMIT_CYCLE_PENALTY if row["limit_cycle"] else 0.0)


def _to_x(p: dict[str, float]) -> np.ndarray:
    return np.log([p[k] for k in PID_KEYS])


def _from_x(x: np.ndarray) -> dict[str, float]:
    out = {}
    for k, v in zip(PID_KEYS, x, strict=True):
        lo, hi = BOUNDS[k]
        out[k] = float(min(max(math.exp(float(v)), lo), hi))
    return out


def tune_pid(
    design_cfg: TwinConfig,
    twins: int = 8,
    iterations: int = 80,
    seed: int = 100,
    sensor: str = "bluetooth",
    ranges: str = "default",
    grid: bool = True,
    progress: Callable[[str], None] | None = None,
    cluster: str | None = None,
) -> dict[str, Any]:
    """Tune the PID's k1, k2, gain and deadband (see the module docstring).

    ``cluster`` (``auto`` or a Ray address; ``twin.experiments.cluster``): every twin run is a
    task on that Ray cluster (the grid's 9 x ``twins`` runs at once, then each evaluation's
    ``twins``); the search itself stays here. Each run depends on its twin and gains alone, so
    the result is the local one.

    Returns {"params": the tuned gains (SI), "objective": J, "start": the grid's best,
    "evaluations": n, "twins", "seed", "sensor", "ranges", "per_twin": rows of the tuned PID}.
    """
    from twin.experiments.cluster import ray_session

    if int(iterations) != iterations or iterations < 1:
        raise ConfigError(f"iterations = {iterations!r}; allowed: an integer >= 1")
    plants = tuning_twins(design_cfg, twins, seed, sensor, ranges)
    with ray_session(cluster):
        return _tune(design_cfg, plants, int(iterations), grid, progress, cluster) | {
            "twins": int(twins),
            "seed": int(seed),
            "sensor": sensor,
            "ranges": ranges,
        }


def _true_rows(part: list[tuple[TwinConfig, TwinConfig, str, dict[str, float]]]) -> list[dict]:
    """Worker: the true-angle metrics of each (design twin, plant, controller kind, params)."""
    return [
        true_metrics(*true_angle_run(c, ControllerDesign(d).controller(kind, p)))
        for d, c, kind, p in part
    ]


def _tune(design_cfg, plants, iterations, grid, progress, cluster) -> dict[str, Any]:
    from scipy.optimize import minimize

    from twin.experiments.cluster import map_chunks

    design = ControllerDesign(design_cfg)
    p_max = design_cfg.pneumatics.supply_pressure_pa
    evals: list[tuple[float, dict[str, float]]] = []

    def rows_many(kind: str, ps: list[dict[str, float]]) -> list[list[dict[str, Any]]]:
        """Rows per twin of each parameter set ``ps`` (here, or every run a cluster task)."""
        ctrl_ps = [p if kind == "open" else {**p, "p_max_pa": p_max} for p in ps]
        if not cluster:
            return [
                [true_metrics(*true_angle_run(c, design.controller(kind, cp))) for c in plants]
                for cp in ctrl_ps
            ]
        parts = [[(design_cfg, c, kind, cp)] for cp in ctrl_ps for c in plants]
        flat = [row for part in map_chunks(_true_rows, parts, 1, cluster) for row in part]
        n = len(plants)
        return [flat[i * n : (i + 1) * n] for i in range(len(ps))]

    def rows_of(p: dict[str, float]) -> list[dict[str, Any]]:
        return rows_many("pid", [p])[0]

    opens = rows_many("open", [{}])[0]

    def objective(p: dict[str, float], rows: list[dict[str, Any]] | None = None) -> float:
        rows = rows_of(p) if rows is None else rows
        cs = [_cost(r, o) for r, o in zip(rows, opens, strict=True)]
        j = float(np.mean(cs) + 0.5 * np.max(cs))
        evals.append((j, p))
        return j

    if grid:
        points = [
            {"k1": k1, "gain_pa_per_rad_s": gain, **GRID_MID}
            for k1 in GRID_K1
            for gain in GRID_GAIN
        ]
        for p, rows in zip(points, rows_many("pid", points), strict=True):
            objective(p, rows)
        if progress:
            progress(f"grid: best J = {min(evals, key=lambda e: e[0])[0]:.3f}")
        start = min(evals, key=lambda e: e[0])[1]
    else:
        start = {"k1": 4.0, "gain_pa_per_rad_s": 4000.0, **GRID_MID}
        objective(start)
    budget = max(iterations - len(evals), 1)
    x0 = _to_x(start)
    simplex = np.vstack([x0] + [x0 + 0.5 * np.eye(len(x0))[i] for i in range(len(x0))])
    minimize(
        lambda x: objective(_from_x(x)),
        x0,
        method="Nelder-Mead",
        options={"maxfev": budget, "initial_simplex": simplex, "xatol": 0.02, "fatol": 1e-3},
    )
    j_best, best = min(evals, key=lambda e: e[0])
    if progress:
        progress(f"tuned: J = {j_best:.3f} after {len(evals)} evaluations")
    return {
        "format": FORMAT,
        "controller": "pid",
        "params": best,
        "objective": j_best,
        "start": start,
        "evaluations": len(evals),
        "per_twin": rows_of(best),
        "open_loop_per_twin": opens,
    }


def write_tuned(path: str | Path, result: dict[str, Any]) -> Path:
    """The tuning result as JSON (what ``--pid-tuned`` reads)."""
    from twin.experiments.runlog import write_json

    return write_json(path, result)


def load_tuned(path: str | Path) -> dict[str, float]:
    """The tuned PID gains (SI: k1, k2, gain_pa_per_rad_s, epsilon_rad_s) of a ``twin tune``
    file; ConfigError (one line) for a file that is not one."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        why = getattr(exc, "strerror", None) or type(exc).__name__
        raise ConfigError(f"--pid-tuned {str(path)!r}: {why}; allowed: a twin tune file") from None
    params = data.get("params") if isinstance(data, dict) else None
    if data.get("format") != FORMAT if isinstance(data, dict) else True:
        raise ConfigError(f"--pid-tuned {str(path)!r}: not a {FORMAT} file; allowed: twin tune's")
    if not isinstance(params, dict) or set(params) != set(PID_KEYS):
        raise ConfigError(
            f"--pid-tuned {str(path)!r}: params = {params!r}; allowed: {', '.join(PID_KEYS)}"
        )
    out = {}
    for k in PID_KEYS:
        v = params[k]
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 <= v < math.inf:
            raise ConfigError(f"--pid-tuned {str(path)!r}: {k} = {v!r}; allowed: finite, >= 0")
        out[k] = float(v)
    return out
