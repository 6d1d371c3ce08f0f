"""Benchmarks of issue 22 (`python scripts/bench.py plugin batch study`): every figure beside
bare ``mj_step`` of the same body model measured in the same run.

- plugin: the regulating closed loop through the README's Python API (a rate brake on two
  chambers, ``run_deactuation`` on ``TwinPlant``) with the chambers plugin and with the ctypes
  period loop, and the plugin model stepped by ``mj_step`` alone, each as % over bare stepping
  (the body model without the gas: plain pressure motors) and as x real time;
- batch: the batched twin's aggregate speed with N = 1, 10, 100, 1000 twins (1 and 2 threads),
  as the ratio of its wall time to N x bare ``mj_step`` of the same simulated time; the memory
  of 1000 twins;
- study: ``twin robustness`` (4 controllers) on 1 and 2 workers, batched and one twin per run,
  with the bare-stepping floor of the same simulated time on that many cores.

"Bare" is ``mj_step`` on the body model of ``build_mjcf`` (the twin's model minus the plugin,
the same damping split), one MjData, the same number of steps, interleaved with the measured
runs. Medians of per-repeat ratios. The machine's load average is noted beside each figure.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _load() -> str:
    return f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"


def _bare(cfg, nstep: int) -> float:
    """Wall [s] of ``nstep`` bare mj_step of the body model (no gas), from a held bend."""
    from twin.physics.body import build_mjcf
    from twin.physics.twin_plant import TwinPlant

    m = mujoco.MjModel.from_xml_string(build_mjcf(cfg))
    m.dof_damping[:] = TwinPlant(cfg).model.dof_damping  # the same implicit half
    d = mujoco.MjData(m)
    d.ctrl[0] = 30e3
    mujoco.mj_step(m, d, nstep=500)  # warm
    mujoco.mj_resetData(m, d)
    d.ctrl[0] = 30e3
    t0 = time.perf_counter()
    mujoco.mj_step(m, d, nstep=nstep)
    wall = time.perf_counter() - t0
    return wall


class _RateBrake:
    """A rate brake: pressure against the angular rate, on the released chamber or its
    opposite, every period (the regulator works on two chambers)."""

    dt = 0.02
    takes_applied_input = False
    input_delay = False

    def reset(self, theta0_rad: float, u0_pa: float = 0.0) -> None:
        self.prev = theta0_rad

    def step(self, theta_rad: float, theta_ref_next_rad: float, **_) -> float:
        rate = (theta_rad - self.prev) / self.dt
        self.prev = theta_rad
        return max(-40e3, min(40e3, -20e3 * rate))

    def signals(self) -> dict[str, float]:
        return {}


def bench_plugin(repeats: int = 7, duration_s: float = 5.0) -> list[dict]:
    from twin.experiments.episode import DeactuationSpec, run_deactuation
    from twin.physics.config import TwinConfig
    from twin.physics.twin_plant import TwinPlant
    from twin.plant import Command, InitialState

    cfg = TwinConfig()
    spec = DeactuationSpec(duration_s=duration_s, pre_release_s=0.0, settle_s=0.0)
    n_steps = round(duration_s / cfg.sim.physics_dt_s)
    plants = {"plugin": TwinPlant(cfg), "ctypes": TwinPlant(cfg, plugin=False)}
    loop: dict[str, list[float]] = {"plugin": [], "ctypes": [], "model": []}
    ratios: dict[str, list[float]] = {k: [] for k in loop}
    for _ in range(repeats):
        bare = _bare(cfg, n_steps)
        for name, plant in plants.items():
            t0 = time.perf_counter()
            run_deactuation(plant, _RateBrake(), spec)
            wall = time.perf_counter() - t0
            loop[name].append(wall)
            ratios[name].append(wall / bare)
        p = plants["plugin"]  # the plugin model alone: mj_step with a regulated command
        p.reset(InitialState.chamber_held(0, 35e3, settle_s=0.0))
        p.write(Command.pressures([20e3, 0, 0, 10e3, 0, 0]))
        t0 = time.perf_counter()
        mujoco.mj_step(p.model, p.data, nstep=n_steps)
        wall = time.perf_counter() - t0
        loop["model"].append(wall)
        ratios["model"].append(wall / bare)
    label = {
        "plugin": "regulating loop (rate brake, README API), chambers plugin",
        "ctypes": "  same loop, ctypes period loop (the previous default)",
        "model": "  the plugin model stepped by mj_step alone (no Python per period)",
    }
    rows = []
    for name in loop:
        rows.append(
            {
                "name": label[name],
                "value": 100 * (statistics.median(ratios[name]) - 1),
                "unit": "% over bare mj_step",
                "note": f"{duration_s / statistics.median(loop[name]):.0f}x real time; median of"
                f" {repeats} per-run ratios; target <= 15 %, >= 150x; {_load()}",
            }
        )
    return rows


def _batch_run(n: int, nthread: int, periods: int) -> tuple[float, float]:
    """(wall [s] of ``periods`` regulated periods of n twins, bare wall for n x the steps)."""
    from twin.physics.batch import BatchTwin
    from twin.physics.config import TwinConfig
    from twin.plant import InitialState

    cfg = TwinConfig()
    bt = BatchTwin([cfg] * n, nthread=nthread)
    bt.reset(InitialState.chamber_held(0, 35e3, settle_s=0.0))
    k = np.arange(periods)
    sp = np.zeros((periods, n, 6))
    sp[:, :, 0] = (20e3 + 15e3 * np.sin(k / 3.0))[:, None]
    sp[:, :, 3] = (20e3 - 15e3 * np.sin(k / 5.0))[:, None]
    t0 = time.perf_counter()
    for j in range(periods):
        bt.write_pressures(sp[j])
        bt.advance_raw()
        bt.link_samples()
    wall = time.perf_counter() - t0
    bare = _bare(cfg, periods * cfg.steps_per_control * min(n, 100)) * max(1, n / 100)
    return wall, bare


def bench_batch(repeats: int = 3) -> list[dict]:
    from twin.physics.batch import BatchTwin
    from twin.physics.config import TwinConfig

    rows = []
    for nthread in (1, 2):
        for n in (1, 10, 100, 1000):
            periods = max(5, min(100, 2000 // n))
            res = [_batch_run(n, nthread, periods) for _ in range(repeats)]
            ratio = statistics.median(w / b for w, b in res)
            wall = statistics.median(w for w, _ in res)
            sim_s = n * periods * 0.02
            rows.append(
                {
                    "name": f"batched twin, {n} twins, {nthread} thread(s)",
                    "value": ratio,
                    "unit": "x bare mj_step wall",
                    "note": f"{sim_s / wall:.0f}x real time in aggregate ({periods} regulated"
                    f" periods each, link samples included); bare on 1 thread; {_load()}",
                }
            )
    before = _rss()
    cfgs = [
        TwinConfig().with_overrides({"body.youngs_modulus_pa": 69e3 * (0.8 + 0.4 * i / 1000)})
        for i in range(1000)
    ]
    bt = BatchTwin(cfgs)
    after = _rss()
    one = BatchTwin([TwinConfig()] * 1000)
    after_one = _rss()
    rows.append(
        {
            "name": "memory of 1000 twins (1000 distinct configs)",
            "value": (after - before) / 2**20,
            "unit": "MiB (RSS)",
            "note": f"allocated by MuJoCo: {bt.memory_bytes() / 2**20:.0f} MiB (mjData buffers and"
            " arenas, models); the rest: one TwinPlant per config; a study's chunk holds 128 twins",
        }
    )
    rows.append(
        {
            "name": "memory of 1000 twins of one config",
            "value": (after_one - after) / 2**20,
            "unit": "MiB (RSS)",
            "note": f"allocated by MuJoCo: {one.memory_bytes() / 2**20:.0f} MiB",
        }
    )
    return rows


def _rss() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _robustness(draws: int, workers: int, extra: list[str]) -> tuple[float, float]:
    """(wall of the draws [s] from the command's own report, design [s])."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "twin.cli", "robustness", "--draws", str(draws)]
        cmd += ["--workers", str(workers), "--no-rrd", "--out", tmp, *extra]
        proc = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)
    line = [x for x in proc.stderr.splitlines() if x.startswith("(design")][-1]
    words = line.split()  # "(design 2.1 s, draws 11.3 s on 2 workers)"
    return float(words[4]), float(words[1])


def bench_study() -> list[dict]:
    from twin.physics.config import TwinConfig

    cfg = TwinConfig()
    e = cfg.experiment
    periods = round(e.pre_release_s / 0.02) + round(e.duration_s / 0.02)
    steps_per_draw = 4 * periods * cfg.steps_per_control + round(e.settle_s / 0.001)
    rows = []
    cases = [(1000, 2, []), (200, 2, []), (200, 1, []), (200, 2, ["--no-batch"])]
    for draws, workers, extra in cases:
        wall, design = _robustness(draws, workers, extra)
        floor = _bare(cfg, 20000) / 20000 * steps_per_draw * draws / workers
        how = "one twin per run" if extra else "batched"
        rows.append(
            {
                "name": f"twin robustness --draws {draws}, 4 controllers, {workers} worker(s),"
                f" {how}",
                "value": wall,
                "unit": "s (draws)",
                "note": f"{wall / floor:.2f}x the bare-mj_step floor of the same steps on"
                f" {workers} core(s) ({floor:.1f} s); design {design:.1f} s more; target"
                f" 1000 draws < 30 s on 2 cores; {_load()}",
            }
        )
    return rows


def bench_gpu(periods: int = 25) -> list[dict]:
    """The GPU path (MuJoCo Warp body + Warp gas kernels) on the device Warp finds (a GPU, else
    its cpu device): aggregate x real time of N worlds of regulated periods, beside bare C
    mj_step on one core in the same run. The kernels compile once (minutes) before timing."""
    try:
        import warp as wp
    except ImportError:
        return [{"name": "GPU path", "value": float("nan"), "unit": "-",
                 "note": "not measured: the extra softtwin[gpu] is not installed"}]  # fmt: skip
    from twin.physics.config import TwinConfig
    from twin.physics.warp_twin import WarpBatchTwin
    from twin.plant import InitialState

    wp.config.quiet = True
    device = "cuda" if wp.is_cuda_available() else "cpu"
    cfg = TwinConfig()
    rows = []
    for n in (16, 256) if device == "cpu" else (1000, 10000):
        wt = WarpBatchTwin([cfg] * n, device=device)
        wt.reset(InitialState.chamber_held(0, 30e3, settle_s=0.0))
        sp = np.zeros((n, 6))
        wt.write_pressures(sp)
        wt.advance()  # compile / warm
        t0 = time.perf_counter()
        for j in range(periods):
            sp[:, 0] = 15e3 + 10e3 * np.sin(j / 2.0)
            wt.write_pressures(sp)
            wt.advance()
            wt.sample(0)
        wall = time.perf_counter() - t0
        bare = _bare(cfg, periods * cfg.steps_per_control * 10) / 10
        rows.append(
            {
                "name": f"GPU path, {n} worlds, device {device}",
                "value": n * periods * 0.02 / wall,
                "unit": "x real time (aggregate)",
                "note": f"bare C mj_step on one core: {periods * 0.02 / bare:.0f}x; {periods}"
                f" regulated periods; {_load()}",
            }
        )
    return rows


def run_benchmarks() -> list[dict]:
    return bench_plugin() + bench_batch() + bench_study() + bench_gpu()
