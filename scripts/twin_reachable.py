"""The best eq. 7 tracking any command sequence reaches on a draw's own twin (full physics).

    python scripts/twin_reachable.py --seed 3 --ranges wide --draws 40,3,0 [--iterations 25]

``twin.experiments.reachable`` bounds a target on the LINEAR command model; this asks the twin:
for each draw of ``twin robustness`` (ideal sensor) the SMC b = 25 (m = 1, k_bar = 500) runs as
designed on the nominal twin, then its first second of commands (50 periods) is optimised on the
draw's own twin (gas, valves, regulator, body: perfect knowledge, no noise) to minimise the eq. 7
RMS of the true angle over the first second, bounded by the draw's supply (L-BFGS-B from the
SMC's own commands, finite differences of 300 Pa; after the first second the SMC's commands as
they were). A local optimum from that start: an upper bound on the twin's best, so a draw whose
bound is under 2 deg is reachable on its own twin, with the commands it prints. Issue 20,
docs/control.md "Fourth round". Slow: ~3500 twin runs per draw.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import minimize

from twin.experiments import robustness as rb
from twin.experiments.design import ControllerDesign
from twin.experiments.identification import SignedSteps, identify_command_model
from twin.experiments.metrics import impedance_tracking_rms_deg
from twin.physics.config import TwinConfig

IMPEDANCE = (1.0, 25.0, 500.0)  # eq. 7's m, b, k_bar: the study's SMC b = 25
SCALE_PA = 1e4  # the optimiser's unit of command [Pa]


def best_on_twin(cfg: TwinConfig, smc_run, iterations: int) -> tuple[float, float, np.ndarray]:
    """(the SMC's eq. 7 RMS [deg], the optimised one [deg], its first-second commands [Pa])."""
    k0, dt = smc_run.release_index, smc_run.dt
    n = round(1.0 / dt)
    applied = np.asarray(smc_run.command_pa[k0:], float)
    supply = cfg.pneumatics.supply_pressure_pa

    def rms(x: np.ndarray) -> float:
        u = np.clip(x * SCALE_PA, -supply, supply)
        run, true = rb.true_angle_run(cfg, SignedSteps([*u, *applied[n:]], dt))
        return impedance_tracking_rms_deg(dt, true, run.release_index, *IMPEDANCE)

    x0 = applied[:n] / SCALE_PA
    start = rms(x0)
    res = minimize(
        rms,
        x0,
        method="L-BFGS-B",
        bounds=[(-supply / SCALE_PA, supply / SCALE_PA)] * n,
        options={"maxiter": int(iterations), "eps": 300.0 / SCALE_PA},
    )
    return start, float(res.fun), np.clip(res.x * SCALE_PA, -supply, supply)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--ranges", choices=tuple(rb.RANGE_SETS), default="wide")
    ap.add_argument("--draws", default="40", help="comma-separated draw indices")
    ap.add_argument("--iterations", type=int, default=25)
    ap.add_argument("--physics-dt-s", type=float, default=None)
    a = ap.parse_args()
    nominal = TwinConfig()
    if a.physics_dt_s:
        nominal = nominal.with_overrides({"sim.physics_dt_s": a.physics_dt_s})
    smc = rb.tracking_smc_params(nominal, "ideal", *IMPEDANCE)
    design = ControllerDesign(nominal, model=identify_command_model(nominal))
    for i in (int(x) for x in a.draws.split(",")):
        t0 = time.perf_counter()
        cfg, f = rb.draw_config(nominal, a.seed, i, "ideal", rb.ranges_named(a.ranges))
        run, true = rb.true_angle_run(cfg, design.controller("smc", smc))
        smc_rms = impedance_tracking_rms_deg(run.dt, true, run.release_index, *IMPEDANCE)
        start, best, u = best_on_twin(cfg, run, a.iterations)
        if abs(start - smc_rms) > 1e-9:
            raise SystemExit(f"draw {i}: the replay gives {start:.4f} deg, the SMC {smc_rms:.4f}")
        print(
            f"draw {i} (E x{f['youngs_modulus']:.2f}, plate x{f['plate_mass']:.2f}): SMC"
            f" {smc_rms:.2f} deg, best command sequence on its own twin {best:.2f} deg"
            f" ({time.perf_counter() - t0:.0f} s)"
        )
        print("  commands [kPa]: " + " ".join(f"{x / 1e3:.1f}" for x in u))


if __name__ == "__main__":
    main()
