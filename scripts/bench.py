"""softtwin benchmarks: prints a table and writes docs/benchmarks.md.

    python scripts/bench.py            # everything
    python scripts/bench.py twin ident # some sections (their rows replaced in the file)

Sections: body (bare mj_step of the body model, old vs new), twin (real-time factor beside bare
mj_step), gas (the plant alone: plugin, ctypes loop and Python gas, worst case and open loop),
ident, controllers, rig, compare, robustness (`twin robustness`, 50 draws), viz, calibration,
firmware, firmware-emulate, and issue 22's plugin, batch, study, gpu (scripts/bench_scale.py).
"Bare mj_step" is always the body model without the gas (plain pressure motors).
Timings are medians over repeats on this machine, measured in one run; ratios compare numbers
from the same run. Nothing here is asserted in tests.
"""

from __future__ import annotations

import importlib
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
from bench_scale import _bare as _bare_wall  # bare mj_step of the body model, no gas plugin

ROOT = Path(__file__).resolve().parents[1]


class _DampingBrake:
    """A trivial controller: brake the return with pressure proportional to the angular rate."""

    dt = 0.02
    takes_applied_input = False

    def reset(self, theta0_rad: float, u0_pa: float = 0.0) -> None:
        self.prev = theta0_rad

    def step(self, theta_rad: float, theta_ref_next_rad: float) -> float:
        rate = (theta_rad - self.prev) / self.dt
        self.prev = theta_rad
        return max(-40e3, min(40e3, -20e3 * rate))

    def signals(self) -> dict[str, float]:
        return {}


def _twin_rtf(controller_factory, repeats: int) -> tuple[float, float, float, int]:
    """(median loop wall [s], median bare wall [s], median ratio, physics steps) for a 5 s run."""
    from twin.experiments.episode import DeactuationSpec, run_deactuation
    from twin.physics.config import TwinConfig
    from twin.physics.twin_plant import TwinPlant

    cfg = TwinConfig()
    spec = DeactuationSpec(duration_s=5.0, pre_release_s=0.0, settle_s=0.0)
    plant = TwinPlant(cfg)
    loop, bare = [], []
    n_steps = round(spec.duration_s / cfg.sim.physics_dt_s)
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_deactuation(plant, controller_factory(), spec)
        loop.append(time.perf_counter() - t0)
        bare.append(_bare_wall(cfg, n_steps))
    ratios = [a / b for a, b in zip(loop, bare, strict=True)]
    return statistics.median(loop), statistics.median(bare), statistics.median(ratios), n_steps


EPISODE_NOTE = (
    "median of per-run ratios; the whole episode (Python controller, run record), the plant"
    " alone is the gas section"
)


def bench_twin(repeats: int = 5) -> list[dict]:
    from controllers.open_loop import OpenLoop, OpenLoopParams
    from twin.experiments.design import ControllerDesign
    from twin.physics.config import TwinConfig

    cfg = TwinConfig()
    design = ControllerDesign(cfg)
    design.arx_model()  # identified once, outside the timed runs
    rows = []
    cases = (
        ("open-loop deactuation (plain exhaust)", lambda: OpenLoop(OpenLoopParams(dt=0.02))),
        ("SMC m=1 b=20 k_bar=500",
         lambda: design.controller("smc", {"m": 1.0, "b": 20.0, "k_bar": 500.0})),
        ("worst case: a damping brake regulating two chambers every period", _DampingBrake),
    )  # fmt: skip
    for label, factory in cases:
        med_loop, med_bare, ratio, n_steps = _twin_rtf(factory, repeats)
        rows += [
            {"name": f"twin closed loop, {label}", "value": 5.0 / med_loop, "unit": "x real time",
             "note": f"pneumatics, sensor, controller, in-memory logging; median of {repeats}"},
            {"name": "  bare mj_step, same model, same run", "value": 5.0 / med_bare,
             "unit": "x real time", "note": f"{n_steps / med_bare:,.0f} steps/s"},
            {"name": "  twin overhead over bare stepping", "value": 100 * (ratio - 1),
             "unit": "%", "note": EPISODE_NOTE},
        ]  # fmt: skip
    return rows


def _worst_case_commands(n_periods: int):
    """Pressure setpoints every period on two opposite chambers (0 and 3), both moving."""
    import numpy as np

    from twin.plant import Command

    k = np.arange(n_periods)
    a = 20e3 + 15e3 * np.sin(2 * np.pi * k / 17)
    b = 20e3 - 15e3 * np.sin(2 * np.pi * k / 13)
    return [Command.pressures([a[i], 0, 0, b[i], 0, 0]) for i in range(n_periods)]


def _plant_rtf(native, commands, repeats: int) -> tuple[float, float, float]:
    """(median plant wall, median bare mj_step wall, median ratio) for the commands, 5 s."""
    from twin.physics.twin_plant import TwinPlant
    from twin.plant import InitialState

    kw = {"plugin": True} if native == "plugin" else {"native": bool(native), "plugin": False}
    plant = TwinPlant(**kw)
    n_steps = len(commands) * plant.cfg.steps_per_control
    loop, bare = [], []
    for _ in range(repeats):
        plant.reset(InitialState(settle_s=0.0))
        t0 = time.perf_counter()
        for cmd in commands:
            plant.step(cmd)
        loop.append(time.perf_counter() - t0)
        # a moving body too (released from a bend), as the plant's is
        bare.append(_bare_wall(plant.cfg, n_steps))
    ratios = [a / b for a, b in zip(loop, bare, strict=True)]
    return statistics.median(loop), statistics.median(bare), statistics.median(ratios)


def _ctypes_per_step_rtf(commands, repeats: int) -> float:
    """Alternative measured: mj_step from Python and one ctypes call of the C gas per step."""
    import ctypes

    import numpy as np

    from twin.physics.twin_plant import TwinPlant
    from twin.plant import InitialState

    plant = TwinPlant(native=True, plugin=False)
    pn, m, d = plant.pneumatics, plant.model, plant.data
    ten, act, n = plant._ten_ids, plant._act_ids, plant.cfg.steps_per_control
    buf = np.zeros(6)
    ptr, ctx = buf.ctypes.data_as(ctypes.c_void_p), pn.ctx_address
    walls = []
    for _ in range(repeats):
        plant.reset(InitialState(settle_s=0.0))
        t0 = time.perf_counter()
        for cmd in commands:
            plant.write(cmd)
            for _ in range(n):
                d.ctrl[act] = pn.p_abs - pn.p_atm
                mujoco.mj_step(m, d)
                buf[:] = d.ten_length[ten]
                pn.lib.gas_steps(ctx, ptr, 1)
            plant._k += 1
            plant._history.clear()
            plant._snapshot()
            plant._last = plant._measure()
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


def bench_gas(repeats: int = 9) -> list[dict]:
    """The plant alone under the worst case and open loop: compiled period, Python, ctypes/step."""
    from twin.plant import Command

    worst = _worst_case_commands(250)
    vent = [Command.exhaust_all()] * 250
    rows = []
    for label, cmds in (
        ("worst case: setpoints every period on chambers 0 and 3", worst),
        ("open loop: all chambers venting", vent),
    ):
        for native, how in (
            ("plugin", "chambers plugin in mj_step"),
            (True, "C period loop (ctypes)"),
            (False, "pure-Python reference"),
        ):
            loop, bare, ratio = _plant_rtf(native, cmds, repeats)
            rows += [
                {
                    "name": f"plant.step, {label}, {how}",
                    "value": 5.0 / loop,
                    "unit": "x real time",
                    "note": f"median of {repeats}; targets >= 100x, <= 30%",
                },
                {
                    "name": "  over bare mj_step, same model, same simulated time",
                    "value": 100 * (ratio - 1),
                    "unit": "%",
                    "note": f"bare: {5.0 / bare:.0f}x real time; median of per-run ratios",
                },
            ]
    loop, bare, _ = _plant_rtf(True, worst, repeats)
    per_step = _ctypes_per_step_rtf(worst, repeats)
    rows.append(
        {
            "name": "  alternative: mj_step in Python + one ctypes gas call per step",
            "value": 5.0 / per_step,
            "unit": "x real time",
            "note": f"same worst case; C period loop {5.0 / loop:.0f}x in the same run",
        }
    )
    return rows  # fmt: skip


def bench_recording(repeats: int = 5) -> list[dict]:
    """What writing run.rrd adds to a simulated run (the recording is written after the run)."""
    from twin import viz
    from twin.experiments.episode import DeactuationSpec, run_deactuation
    from twin.physics.body import body_names, geometry_meta
    from twin.physics.config import TwinConfig
    from twin.physics.twin_plant import TwinPlant

    cfg = TwinConfig()
    spec = DeactuationSpec(duration_s=5.0)
    plant = TwinPlant(cfg)
    sims, recs = [], []
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats + 1):
            t0 = time.perf_counter()
            run = run_deactuation(plant, _DampingBrake(), spec, record_bodies=True)
            sim = time.perf_counter() - t0
            run.body_names, run.meta["geometry"] = body_names(cfg), geometry_meta(cfg)
            t0 = time.perf_counter()
            viz.record_run(Path(tmp) / f"run{i}.rrd", run, name="bench")
            rec = time.perf_counter() - t0
            if i:  # the first recording pays one-off imports and caches
                sims.append(sim)
                recs.append(rec)
    ratios = [r / s for r, s in zip(recs, sims, strict=True)]
    return [
        {
            "name": "simulated run, 5 s + reset, bodies recorded",
            "value": statistics.median(sims),
            "unit": "s",
            "note": f"median of {repeats}",
        },
        {
            "name": "writing its run.rrd (send_columns)",
            "value": statistics.median(recs),
            "unit": "s",
            "note": "warm process; `import rerun` costs ~0.6 s once per process",
        },
        {
            "name": "recording overhead on the run",
            "value": 100 * statistics.median(ratios),
            "unit": "%",
            "note": "median of per-run ratios (target <= 10%)",
        },
    ]


def bench_compare() -> list[dict]:
    """Wall time of a full ``twin compare --no-rrd --json`` (cold process, target < 10 s)."""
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
            "note": f"cold process, --no-rrd; target < 5 s; load average {os.getloadavg()[0]:.1f}",
        }
    ]


def bench_robustness() -> list[dict]:
    """Wall time of ``twin robustness`` (50 draws x 4 controllers, 2 workers, cold process),
    with the design (ARX + ZN on the nominal twin) and the draws split from its own report."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "twin.cli", "robustness", "--no-rrd", "--out", tmp],
            check=True,
            capture_output=True,
            text=True,
        )
        wall = time.perf_counter() - t0
    line = [x for x in proc.stderr.splitlines() if x.startswith("(design")][-1]
    words = line.split()  # "(design 2.1 s, draws 11.3 s on 2 workers)"
    design_s, draws_s = float(words[1]), float(words[4])
    return [
        {"name": "twin robustness (50 draws x 4 controllers, 2 workers)", "value": wall,
         "unit": "s", "note": "cold process, --no-rrd, PNG written; target < 60 s"},
        {"name": "  of which design (ARX identification + ZN on the nominal twin)",
         "value": design_s, "unit": "s", "note": "from the command's own report"},
        {"name": "  of which the 200 deactuations", "value": draws_s, "unit": "s",
         "note": "from the command's own report"},
    ]  # fmt: skip


def bench_body(repeats: int = 9, nstep: int = 5000) -> list[dict]:
    """Bare ``mj_step`` of the body model: hinge pairs with fixed tendons vs the previous ball
    joints with spatial tendons, 5 and 10 segments, interleaved repeats in one run."""
    from twin.physics.body import build_mjcf
    from twin.physics.config import BodyConfig, TwinConfig

    rows = []
    for n in (5, 10):
        cfg = TwinConfig(body=BodyConfig(n_segments=n))
        models = {}
        for legacy in (False, True):
            m = mujoco.MjModel.from_xml_string(build_mjcf(cfg, legacy=legacy))
            models[legacy] = (m, mujoco.MjData(m))
        times: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(repeats):
            for legacy, (m, d) in models.items():
                mujoco.mj_resetData(m, d)
                d.ctrl[0] = 30e3  # a held chamber, then free motion: a typical run's work
                t0 = time.perf_counter()
                mujoco.mj_step(m, d, nstep=nstep)
                times[legacy].append(time.perf_counter() - t0)
        new, old = statistics.median(times[False]), statistics.median(times[True])
        ratios = [o / w for o, w in zip(times[True], times[False], strict=True)]
        rows += [
            {"name": f"bare mj_step, body model, {n} segments: hinge pairs + fixed tendons",
             "value": nstep / new, "unit": "steps/s", "note": f"median of {repeats}"},
            {"name": f"  previous ball joints + spatial tendons, {n} segments",
             "value": nstep / old, "unit": "steps/s", "note": "same run, interleaved"},
            {"name": "  speed-up of the hinge-pair model", "value": statistics.median(ratios),
             "unit": "x", "note": "median of per-repeat ratios"},
        ]  # fmt: skip
    return rows


SECTIONS: dict[str, Callable[[], list[dict]] | str] = {
    "body": bench_body,
    "twin": bench_twin,
    "gas": bench_gas,
    "recording": bench_recording,
    "ident": "twin.ident.bench",
    "controllers": "controllers.bench",
    "rig": "twin.rig.bench",
    "compare": bench_compare,
    "robustness": bench_robustness,
    "viz": "twin.viz.bench",
    "calibration": "twin.calibration.bench",
    "firmware": "bench_firmware",  # scripts/bench_firmware.py: simavr cycle counts, AVR sizes
    "firmware-emulate": "bench_firmware_emulate",  # twin emulate --firmware: real-time ratio, CPU
    # issue 22 (scripts/bench_scale.py): the plugin, the batched twin, the study
    "plugin": lambda: importlib.import_module("bench_scale").bench_plugin(),
    "batch": lambda: importlib.import_module("bench_scale").bench_batch(),
    "study": lambda: importlib.import_module("bench_scale").bench_study(),
    "gpu": lambda: importlib.import_module("bench_scale").bench_gpu(),
}


def _run_section(name: str) -> list[dict]:
    target = SECTIONS[name]
    if callable(target):
        return target()
    module = importlib.import_module(target)
    return module.run_benchmarks()


def _fmt(v: float) -> str:
    if isinstance(v, int) or (isinstance(v, float) and v.is_integer() and abs(v) < 1e9):
        return f"{int(v)}"
    return f"{v:.4g}" if math.isfinite(v) else str(v)


def main(argv: list[str]) -> int:
    chosen = argv or list(SECTIONS)
    unknown = [s for s in chosen if s not in SECTIONS]
    if unknown:
        print(f"unknown section(s) {unknown}; allowed: {', '.join(SECTIONS)}", file=sys.stderr)
        return 2
    rows: list[tuple[str, dict]] = []
    for s in chosen:
        print(f"[bench] {s} ...", file=sys.stderr, flush=True)
        for r in _run_section(s):
            rows.append((s, r))
    lines = [
        "# softtwin benchmarks",
        "",
        f"Written by `python scripts/bench.py` on {time.strftime('%Y-%m-%d')}:"
        f" {platform.machine()}, {platform.python_implementation()} {platform.python_version()},"
        f" mujoco {mujoco.__version__}.",
        "Medians over repeats, measured in one run; ratios compare numbers from that run.",
        "",
        "| section | what | value | unit | note |",
        "|---|---|---|---|---|",
    ]
    for s, r in rows:
        lines.append(
            f"| {s} | {r['name']} | {_fmt(r['value'])} | {r['unit']} | {r.get('note', '')} |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    out = ROOT / "docs" / "benchmarks.md"
    if argv and out.exists():
        text = _merge_sections(out.read_text(), lines, chosen)
    out.parent.mkdir(exist_ok=True)
    out.write_text(text)
    print(f"wrote {out}" + (f" (sections {', '.join(chosen)})" if argv else ""), file=sys.stderr)
    return 0


def _merge_sections(old: str, new_lines: list[str], chosen: list[str]) -> str:
    """``old`` benchmarks.md with the rows of the ``chosen`` sections replaced by the new ones
    (in place of the first old row of that section, or at the end); other rows kept."""
    header = [ln for ln in new_lines if not ln.startswith("| ") or ln.startswith("| section")]
    fresh: dict[str, list[str]] = {s: [] for s in chosen}
    for ln in new_lines:
        cell = ln.split("|")[1].strip() if ln.startswith("| ") else ""
        if cell in fresh:
            fresh[cell].append(ln)
    rows, placed = [], set()
    for ln in old.splitlines():
        if not ln.startswith("| ") or ln.startswith("| section"):
            continue
        cell = ln.split("|")[1].strip()
        if cell in fresh:
            if cell not in placed:
                rows += fresh[cell]
                placed.add(cell)
            continue
        rows.append(ln)
    for s in chosen:
        if s not in placed:
            rows += fresh[s]
    return "\n".join(header + rows) + "\n"


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
