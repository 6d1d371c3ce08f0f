"""Monte Carlo robustness study: controllers designed once on the nominal twin, run on N twins.

Each draw i samples EVERY parameter below independently and uniformly within its range, from a
generator seeded by (seed, i) alone, so a draw does not depend on the number of workers or on
the order the draws run in. The ranges are issue 10's scenario table, as intervals:

==========================  ======================================  =====================
parameter                   config key(s)                           range (x nominal)
==========================  ======================================  =====================
Young's modulus             body.youngs_modulus_pa                  0.8 .. 1.2
Rayleigh damping            body.damping_beta_s                     0.7 .. 1.3
plate mass                  body.plate_mass_kg                      0.5 .. 1.5
inflate conductance         pneumatics.inflate_conductance_m3_s_pa  0.7 .. 1.3
exhaust conductance         pneumatics.exhaust_conductance_m3_s_pa  0.7 .. 1.3 (own draw)
supply pressure             pneumatics.supply_pressure_pa           0.9 .. 1.0
valve delay                 pneumatics.valve_delay_s                1.0 .. 2.0
sensor (``sensor="mixed"``) the bluetooth preset's sensor           with probability 1/2
==========================  ======================================  =====================

``sensor``: "ideal" (the config's sensor in every draw), "bluetooth" (the paper's HC-05 link in
every draw) or "mixed". The sensor's own noise and drops are seeded by the config, identical
for every controller of a draw. Metrics are on the TRUE plate angle (the twin's body, not the
sensor): overshoot, residual vibration, 2 % settling (``twin.experiments.metrics``), the
largest |angle| and the valve switches per second over the last second, the limit-cycle detector
(peak to peak and valve switches per second over the last 0.5 s) and, for an impedance
controller, the eq. 7 tracking error (``twin.experiments.metrics``). A controller "beats open
loop" on a metric when it is lower than open loop's on the same draw by the relative margin of
``metrics.BEAT_MARGINS`` (overshoot and settling 20 % lower, residual vibration half); on a draw
when it beats it on all three.

``RANGE_SETS`` names the ranges a study may use: "default" (the table above) and "wide" (issue
20's envelope: E 0.7 .. 1.3, damping 0.55 .. 1.45, plate mass 0.2 .. 1.8, the rest as above).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from twin.experiments.cluster import chunks, map_chunks
from twin.experiments.design import ControllerDesign
from twin.experiments.episode import DeactuationSpec, run_deactuation
from twin.experiments.metrics import (
    beats_open_loop,
    deactuation_metrics,
    impedance_tracking_rms_deg,
    limit_cycle_metrics,
)
from twin.physics.config import ConfigError, TwinConfig, preset

RANGES: dict[str, tuple[tuple[str, ...], float, float]] = {
    "youngs_modulus": (("body.youngs_modulus_pa",), 0.8, 1.2),
    "damping": (("body.damping_beta_s",), 0.7, 1.3),
    "plate_mass": (("body.plate_mass_kg",), 0.5, 1.5),
    "inflate_conductance": (("pneumatics.inflate_conductance_m3_s_pa",), 0.7, 1.3),
    "exhaust_conductance": (("pneumatics.exhaust_conductance_m3_s_pa",), 0.7, 1.3),
    "supply": (("pneumatics.supply_pressure_pa",), 0.9, 1.0),
    "valve_delay": (("pneumatics.valve_delay_s",), 1.0, 2.0),
}
WIDE_RANGES = {
    **RANGES,
    "youngs_modulus": (("body.youngs_modulus_pa",), 0.7, 1.3),
    "damping": (("body.damping_beta_s",), 0.55, 1.45),
    "plate_mass": (("body.plate_mass_kg",), 0.2, 1.8),
}
RANGE_SETS: dict[str, dict[str, tuple[tuple[str, ...], float, float]]] = {
    "default": RANGES,
    "wide": WIDE_RANGES,
}
# issue 10's scenario table: name -> [(config key, relative change)] or a preset (its sensor)
SCENARIOS: dict[str, Any] = {
    "nominal": [],
    "E -20%": [("body.youngs_modulus_pa", -0.2)],
    "E +20%": [("body.youngs_modulus_pa", 0.2)],
    "damping -30%": [("body.damping_beta_s", -0.3)],
    "damping +30%": [("body.damping_beta_s", 0.3)],
    "plate mass -50%": [("body.plate_mass_kg", -0.5)],
    "plate mass +50%": [("body.plate_mass_kg", 0.5)],
    "conductances -30%": [
        ("pneumatics.inflate_conductance_m3_s_pa", -0.3),
        ("pneumatics.exhaust_conductance_m3_s_pa", -0.3),
    ],
    "conductances +30%": [
        ("pneumatics.inflate_conductance_m3_s_pa", 0.3),
        ("pneumatics.exhaust_conductance_m3_s_pa", 0.3),
    ],
    "supply -10%": [("pneumatics.supply_pressure_pa", -0.1)],
    "valve delay x2": [("pneumatics.valve_delay_s", 1.0)],
    "bluetooth": "bluetooth",
}


def scenario_config(nominal: TwinConfig, spec: Any) -> TwinConfig:
    """The plant of one scenario: ``nominal`` with keys scaled, or with a preset's sensor."""
    if isinstance(spec, str):
        return dataclasses.replace(nominal, sensor=preset(spec).sensor)
    overrides = {}
    for key, rel in spec:
        section, name = key.split(".")
        overrides[key] = getattr(getattr(nominal, section), name) * (1.0 + rel)
    return nominal.with_overrides(overrides) if overrides else nominal


SENSORS = ("ideal", "bluetooth", "mixed")
METRICS = ("overshoot_deg", "residual_deg", "settling_s")
TRACKING_OK_DEG = 2.0  # eq. 7 tracking RMS a draw must stay within (issue 20) [deg]
DEG = math.pi / 180.0


def ranges_named(name: str) -> dict[str, tuple[tuple[str, ...], float, float]]:
    """The ranges of ``RANGE_SETS[name]`` (ConfigError naming the allowed sets)."""
    if name not in RANGE_SETS:
        raise ConfigError(f"ranges = {name!r}; allowed: {', '.join(RANGE_SETS)}")
    return RANGE_SETS[name]


def draw_config(
    nominal: TwinConfig,
    seed: int,
    index: int,
    sensor: str = "ideal",
    ranges: dict[str, tuple[tuple[str, ...], float, float]] | None = None,
):
    """(plant config, {parameter: factor, "bluetooth": 0/1}) of draw ``index`` for ``seed``,
    every parameter of ``ranges`` (default ``RANGES``) drawn uniformly in its range."""
    if sensor not in SENSORS:
        raise ConfigError(f"sensor = {sensor!r}; allowed: {', '.join(SENSORS)}")
    ranges = RANGES if ranges is None else ranges
    rng = np.random.default_rng([int(seed), int(index)])
    factors = {name: float(rng.uniform(lo, hi)) for name, (_, lo, hi) in ranges.items()}
    bt = sensor == "bluetooth" or (sensor == "mixed" and bool(rng.random() < 0.5))
    overrides: dict[str, Any] = {}
    for name, (keys, _, _) in ranges.items():
        for key in keys:
            section, field = key.split(".")
            overrides[key] = getattr(getattr(nominal, section), field) * factors[name]
    cfg = nominal.with_overrides(overrides)
    if bt:
        cfg = dataclasses.replace(cfg, sensor=preset("bluetooth").sensor)
    return cfg, {**factors, "bluetooth": int(bt)}


class TrueAngleRecorder:
    """A Plant wrapper that logs the TRUE signed plate angle [rad] after every reset/advance."""

    def __init__(self, plant, chamber: int) -> None:
        self.plant, self.chamber = plant, chamber
        self.control_period_s = plant.control_period_s
        self.true_rad: list[float] = []

    def _true(self) -> None:
        from twin.physics.sensor import tilt_from_quat
        from twin.plant import CHAMBER_SPACING_RAD

        p = self.plant
        angle, direction = tilt_from_quat(p.data.sensordata[p._quat_adr : p._quat_adr + 4])
        away = self.chamber * CHAMBER_SPACING_RAD + math.pi
        self.true_rad.append(angle * math.cos(direction - away))

    def reset(self, initial):
        m = self.plant.reset(initial)
        self.true_rad = []
        self._true()
        return m

    def write(self, command) -> None:
        self.plant.write(command)

    def advance(self) -> None:
        self.plant.advance()
        self._true()

    def read(self):
        return self.plant.read()


def true_angle_run(cfg: TwinConfig, controller) -> tuple[Any, np.ndarray]:
    """(RunRecord, true signed angle [rad] per sample) of the default deactuation on ``cfg``."""
    from twin.physics.twin_plant import TwinPlant

    spec = DeactuationSpec.from_config(cfg.experiment)
    plant = TrueAngleRecorder(TwinPlant(cfg), spec.chamber)
    try:
        run = run_deactuation(plant, controller, spec)
    finally:
        plant.plant.close()
    return run, np.asarray(plant.true_rad)


def true_metrics(
    run, true: np.ndarray, impedance: tuple[float, float, float] | None = None
) -> dict[str, Any]:
    """Overshoot, residual, settling of the true angle, the last second's max |angle| and valve
    switches per second, the limit-cycle detector (last 0.5 s) and, with ``impedance`` = (m, b,
    k_bar), the eq. 7 tracking RMS over the first second (else None). A run that never settles
    gets the length of the run after the release as its settling time (it cannot beat a run
    that settles)."""
    k0, dt = run.release_index, run.dt
    mt = deactuation_metrics(run.t_s, true, k0)
    settling = mt["settling_time_s"]
    if settling is None:
        settling = float(run.t_s[-1] - run.t_s[k0]) + dt
    n_last = round(1.0 / dt)
    switches = int(np.count_nonzero(np.diff(run.valve_state[-n_last - 1 :].astype(int), axis=0)))
    lc = limit_cycle_metrics(run.t_s, true, run.valve_state)
    lc.pop("window_s")
    tracking = None
    if impedance is not None:
        tracking = impedance_tracking_rms_deg(dt, true, k0, *impedance)
    return {
        "overshoot_deg": float(mt["overshoot_deg"]),
        "residual_deg": float(mt["residual_vibration_deg"]),
        "settling_s": float(settling),
        "settled": bool(mt["settled"]),
        "last_s_max_abs_deg": float(np.max(np.abs(true[-n_last:])) / DEG),
        "switches_per_s_last_s": switches / (n_last * dt),
        **lc,
        "tracking_rms_deg": tracking,
    }


@dataclasses.dataclass(frozen=True)
class DrawJob:
    """Draw ``index``: every controller of ``controllers`` (label -> (kind, SI params))."""

    index: int
    seed: int
    sensor: str
    nominal: TwinConfig  # the base of the plant draws (may itself be --perturb'ed)
    controllers: dict[str, tuple[str, dict[str, Any]]]
    design_cfg: TwinConfig  # the nominal twin the controllers were designed on
    model: Any = None
    ranges: dict[str, tuple[tuple[str, ...], float, float]] | None = None  # None: RANGES


def draw_lanes(job: DrawJob, design: ControllerDesign | None = None):
    """(plant config, factors, [controller per label]) of draw ``job``: what its runs need."""
    cfg, factors = draw_config(job.nominal, job.seed, job.index, job.sensor, job.ranges)
    design = design or ControllerDesign(job.design_cfg, model=job.model)
    ctrls = [design.controller(kind, params) for kind, params in job.controllers.values()]
    return cfg, factors, ctrls


def draw_result(job: DrawJob, factors: dict[str, Any], runs: list) -> dict[str, Any]:
    """``run_draw``'s result from the (RunRecord, true angle) of each controller, in order."""
    rows, traces, t = [], {}, None
    for (label, (kind, params)), (run, true) in zip(job.controllers.items(), runs, strict=True):
        imp = (params["m"], params["b"], params["k_bar"]) if kind == "smc" else None
        rows.append({"draw": job.index, "controller": label, **true_metrics(run, true, imp)})
        k0 = run.release_index
        traces[label] = (true[k0:] / DEG).astype(np.float32)
        t = run.t_s[k0:] - run.t_s[k0]
    return {"draw": job.index, "factors": factors, "rows": rows, "traces": traces, "t_s": t}


def run_draw(job: DrawJob) -> dict[str, Any]:
    """Worker: one plant draw, every controller on it. Returns factors, rows and true angles."""
    cfg, factors, ctrls = draw_lanes(job)
    return draw_result(job, factors, [true_angle_run(cfg, ctrl) for ctrl in ctrls])


def run_draws(
    jobs: list[DrawJob],
    workers: int = 2,
    on_done=None,
    batched: bool | None = None,
    cluster: str | None = None,
) -> list[dict[str, Any]]:
    """Every draw on ``workers`` processes (or on the Ray ``cluster``); results in draw order
    (``on_done()`` per draw). ``batched`` (None: where the chambers plugin builds): chunks of
    draws, each one ``mujoco.batch`` of all their twins (``twin.experiments.lockstep``), the
    same results as one run per draw."""
    if batched is None:
        from twin.physics import gas_native

        batched = gas_native.load() is not None
    if any(j.nominal.pneumatics.actuation == "board" for j in jobs):
        batched = False  # the board's regulator runs in TwinPlant.advance, not in the batch
    fn = run_draw_chunk if batched else _run_draw_list
    # chunks of draws where they are batched or go to a cluster; else one draw per task
    parts = chunks(jobs, workers) if batched or cluster else [[j] for j in jobs]
    out = []
    for part in map_chunks(fn, parts, workers, cluster):
        out += part
        for _ in part:
            if on_done:
                on_done()
    return out


def _run_draw_list(jobs: list[DrawJob]) -> list[dict[str, Any]]:
    return [run_draw(j) for j in jobs]


def run_draw_chunk(jobs: list[DrawJob]) -> list[dict[str, Any]]:
    """``run_draw`` of each job, all their twins as the lanes of one batch (the same results)."""
    from twin.experiments.lockstep import run_job_chunk

    return run_job_chunk(draw_lanes, draw_result, jobs)


def beats(row: dict[str, float], open_row: dict[str, float]) -> dict[str, bool]:
    """Per metric: does ``row`` beat open loop with the margin (``metrics.beats_open_loop``)?"""
    return beats_open_loop(row, open_row)


def summarize(results: list[dict[str, Any]], labels: list[str]) -> dict[str, dict[str, Any]]:
    """Per controller: share of draws beating open loop per metric and on all three, median and
    worst (largest) of each metric, worst last-second |angle|, draws within 0.5 deg there."""
    opens = {r["draw"]: row for r in results for row in r["rows"] if row["controller"] == "open"}
    out: dict[str, dict[str, Any]] = {}
    for label in labels:
        rows = [row for r in results for row in r["rows"] if row["controller"] == label]
        s: dict[str, Any] = {"draws": len(rows)}
        if label != "open":
            verdicts = [beats(row, opens[row["draw"]]) for row in rows]
            for m in METRICS:
                s[f"beats_{m}"] = sum(v[m] for v in verdicts) / len(rows)
            s["beats_all"] = sum(all(v.values()) for v in verdicts) / len(rows)
            s["failed_draws"] = [
                row["draw"] for row, v in zip(rows, verdicts, strict=True) if not all(v.values())
            ]
        for m in (*METRICS, "last_s_max_abs_deg", "switches_per_s_last_s"):
            vals = np.array([row[m] for row in rows])
            s[f"median_{m}"] = float(np.median(vals))
            s[f"worst_{m}"] = float(np.max(vals))
        s["quiet_last_s"] = sum(row["last_s_max_abs_deg"] <= 0.5 for row in rows) / len(rows)
        s["limit_cycles"] = sum(bool(row["limit_cycle"]) for row in rows)
        s["limit_cycle_draws"] = [row["draw"] for row in rows if row["limit_cycle"]]
        s["worst_last_p2p_deg"] = float(max(row["last_p2p_deg"] for row in rows))
        if all(row["tracking_rms_deg"] is not None for row in rows):
            trk = np.array([row["tracking_rms_deg"] for row in rows])
            s["median_tracking_rms_deg"] = float(np.median(trk))
            s["worst_tracking_rms_deg"] = float(np.max(trk))
            s["tracking_within_2deg"] = float(np.mean(trk <= TRACKING_OK_DEG))
        out[label] = s
    return out


def sensor_knowledge(nominal: TwinConfig, sensor: str) -> dict[str, float]:
    """What the tracking SMC's design knows of the study's sensor: its age [s] and noise [rad]
    (the HC-05 preset's for "bluetooth" and "mixed": a user who may read that link designs
    for it; the nominal config's for "ideal")."""
    s = preset("bluetooth").sensor if sensor in ("bluetooth", "mixed") else nominal.sensor
    return {"sensor_latency_s": s.latency_s, "sensor_noise_std_rad": s.noise_std_rad}


def tracking_smc_params(
    nominal: TwinConfig, sensor: str, m: float = 1.0, b: float = 25.0, k_bar: float = 500.0
) -> dict[str, Any]:
    """The default tracking SMC's parameters for a study on ``sensor``: impedance (m, b, k_bar)
    of eq. 7, the supply as its pressure limit [Pa] and what it knows of the sensor."""
    return {
        "m": m, "b": b, "k_bar": k_bar, "p_max_pa": nominal.pneumatics.supply_pressure_pa,
        "variant": "tracking", **sensor_knowledge(nominal, sensor),
    }  # fmt: skip


def study_controllers(
    p_max_pa: float,
    zn: dict[str, float] | None,
    smc_extra: dict[str, Any] | None = None,
    tuned: dict[str, float] | None = None,
) -> dict[str, tuple[str, dict[str, Any]]]:
    """Open loop, SMC b = 20 and b = 25 (m = 1, k_bar = 500), the ZN PID (if ``zn``) and the
    tuned PID (if ``tuned``: gains of a ``twin tune`` file)."""
    smc = {"m": 1.0, "k_bar": 500.0, "p_max_pa": p_max_pa, **(smc_extra or {})}
    out: dict[str, tuple[str, dict[str, Any]]] = {
        "open": ("open", {}),
        "smc_b20": ("smc", {**smc, "b": 20.0}),
        "smc_b25": ("smc", {**smc, "b": 25.0}),
    }
    if zn is not None:
        pid = {k: zn[k] for k in ("k1", "k2", "gain_pa_per_rad_s")}
        out["pid_zn"] = ("pid", {**pid, "p_max_pa": p_max_pa})
    if tuned is not None:
        out["pid_tuned"] = ("pid", {**tuned, "p_max_pa": p_max_pa})
    return out


def run_study(
    design_cfg: TwinConfig,
    plant_base: TwinConfig,
    controllers: dict[str, tuple[str, dict[str, Any]]],
    model,
    draws: int = 50,
    seed: int = 0,
    sensor: str = "ideal",
    workers: int = 2,
    on_done=None,
    ranges: str = "default",
    cluster: str | None = None,
    batched: bool | None = None,
) -> dict[str, Any]:
    """The study: ``draws`` plant draws around ``plant_base`` within ``RANGE_SETS[ranges]``,
    the controllers designed on ``design_cfg``; ``cluster``/``batched``: see ``run_draws`` (the
    results are the same on every path). Returns {"summary", "rows", "draws" (factors),
    "traces", "t_s"}."""
    table = ranges_named(ranges)
    if int(draws) != draws or draws < 1:
        raise ConfigError(f"draws = {draws!r}; allowed: an integer >= 1")
    jobs = [
        DrawJob(i, seed, sensor, plant_base, controllers, design_cfg, model, table)
        for i in range(draws)
    ]
    results = run_draws(jobs, workers, on_done, batched, cluster)
    return {
        "summary": summarize(results, list(controllers)),
        "rows": [
            row | {"bluetooth": r["factors"]["bluetooth"]} for r in results for row in r["rows"]
        ],
        "draws": [{"draw": r["draw"], **r["factors"]} for r in results],
        "traces": {r["draw"]: r["traces"] for r in results},
        "t_s": results[0]["t_s"],
    }
