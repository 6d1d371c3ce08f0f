"""Instructions per control period of the twin, counted by callgrind (deterministic on a loaded
machine, unlike wall time).

    python scripts/period_cost.py            # worst case, open loop, bare mj_step
    python scripts/period_cost.py worst      # one case

Each case runs 50 and 250 periods under ``valgrind --tool=callgrind`` (single-threaded BLAS,
fixed hash seed); the difference over 200 periods removes start-up and imports. Cases: ``worst``
(pressure setpoints every period on chambers 0 and 3, as scripts/bench.py), ``vent`` (all
chambers exhausting), ``bare`` (mj_step alone, 20 steps per period, a moving body).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = ("worst", "vent", "bare")


def _child(case: str, n: int) -> None:
    import mujoco

    sys.path.insert(0, str(ROOT / "scripts"))
    from bench import _worst_case_commands

    from twin.physics.twin_plant import TwinPlant
    from twin.plant import Command, InitialState

    plant = TwinPlant()
    if case == "bare":
        plant.reset(InitialState(held_pressure_pa=[30e3, 0, 0, 10e3, 0, 0], settle_s=0.0))
        mujoco.mj_step(plant.model, plant.data, nstep=n * plant.cfg.steps_per_control)
        return
    cmds = _worst_case_commands(250) if case == "worst" else [Command.exhaust_all()] * 250
    plant.reset(InitialState(settle_s=0.0))
    for c in cmds[:n]:
        plant.step(c)


def _instructions(case: str, n: int) -> int:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}
    with tempfile.TemporaryDirectory() as tmp:
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/cg.out"]
        cmd += [sys.executable, __file__, "--child", case, str(n)]
        res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return int(re.search(r"Collected : (\d+)", res.stderr).group(1))


def main(argv: list[str]) -> int:
    if argv[:1] == ["--child"]:
        _child(argv[1], int(argv[2]))
        return 0
    chosen = argv or list(CASES)
    bad = [c for c in chosen if c not in CASES]
    if bad:
        print(f"unknown case(s) {bad}; allowed: {', '.join(CASES)}", file=sys.stderr)
        return 2
    per = {c: (_instructions(c, 250) - _instructions(c, 50)) / 200 for c in chosen}
    for c, v in per.items():
        extra = f"  ({100 * (v / per['bare'] - 1):+.1f}% over bare)" if "bare" in per else ""
        print(f"{c:6s} {v:12,.0f} instructions per control period{extra}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
