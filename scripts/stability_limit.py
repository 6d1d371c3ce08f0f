"""Measure the physics step at which the undamped body model goes unstable, beside the bound.

    python scripts/stability_limit.py [N ...]     # default 5 10 20

For each segment count and integrator: zero damping, a random small initial velocity that excites
every mode, 4000 steps; the step is unstable when the motion grows 100-fold or MuJoCo warns. The
largest stable step is bisected to 1% and printed beside 2 / omega_max (the explicit-stiffness
bound of semi-implicit Euler, with omega_max from ``twin.physics.body.fastest_mode_hz``) and the
limit the config enforces (``twin.physics.config.stable_step_limit_s``).
"""

from __future__ import annotations

import math
import sys

import mujoco
import numpy as np

from twin.physics.body import build_mjcf, fastest_mode_hz
from twin.physics.config import BodyConfig, SimConfig, TwinConfig, stable_step_limit_s


def _stable(cfg: TwinConfig, dt: float, steps: int = 4000) -> bool:
    m = mujoco.MjModel.from_xml_string(build_mjcf(cfg))
    m.opt.timestep = dt
    m.dof_damping[:] = 0.0
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    d.qvel[:] = 1e-3 * rng.standard_normal(m.nv)
    mujoco.mj_forward(m, d)
    v0 = np.linalg.norm(d.qvel)
    for _ in range(steps // 100):
        mujoco.mj_step(m, d, nstep=100)
        if any(w.number for w in d.warning) or not np.all(np.isfinite(d.qvel)):
            return False
        if np.linalg.norm(d.qvel) > 100 * v0 + 1e-2:
            return False
    return True


def largest_stable_step_s(cfg: TwinConfig) -> float:
    lo, hi = 1e-5, 0.02
    while hi / lo > 1.01:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if _stable(cfg, mid) else (lo, mid)
    return lo


def main(argv: list[str]) -> int:
    counts = [int(a) for a in argv] or [5, 10, 20]
    mujoco.set_mju_user_warning(
        lambda msg: None
    )  # divergence is expected here, read from d.warning
    print("| N | integrator | fastest mode [Hz] | 2/omega_max [ms] | measured limit [ms] |"
          " config allows [ms] |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for n in counts:
        body = BodyConfig(n_segments=n, damping_beta_s=0.0)
        f = fastest_mode_hz(body)
        for integ in ("implicitfast", "implicit", "Euler", "RK4"):
            # any valid step here: _stable sets the step under test on the compiled model
            cfg = TwinConfig(body=body, sim=SimConfig(physics_dt_s=1e-4, integrator=integ))
            meas = largest_stable_step_s(cfg)
            allowed = stable_step_limit_s(body, integ)
            print(f"| {n} | {integ} | {f:.1f} | {2e3 / (2 * math.pi * f):.3f} | {meas * 1e3:.3f} |"
                  f" {allowed * 1e3:.3f} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
