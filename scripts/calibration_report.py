"""The recovered-vs-true tables of docs/calibration.md: twin-made logs calibrated from the paper
preset (cases: fast-test, blind-delay-latency, default-7, five-determined, pressures-mode).

    python scripts/calibration_report.py [case ...]
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

from twin.calibration import calibrate
from twin.calibration.synthetic import write_cycle_log
from twin.physics.config import TwinConfig

NOISE_RAD = math.radians(0.2)
T4 = {
    "body.youngs_modulus_pa": 80e3,
    "body.damping_beta_s": 0.018,
    "pneumatics.inflate_conductance_m3_s_pa": 5e-9,
    "sensor.latency_s": 0.015,
}
T7 = T4 | {
    "body.plate_mass_kg": 0.013,
    "pneumatics.exhaust_conductance_m3_s_pa": 2.5e-9,
    "pneumatics.valve_delay_s": 0.008,
}
T5 = {k: T7[k] for k in (*list(T4)[:2], "body.plate_mass_kg", *list(T4)[2:])}
TP = {k: T7[k] for k in ("body.youngs_modulus_pa", "body.damping_beta_s", "body.plate_mass_kg",
                         "sensor.latency_s")}  # fmt: skip
CASES = {
    "fast-test": (T4, 4, list(T4), {"n_starts": 1}),
    "blind-delay-latency": (
        T4, 4, ["pneumatics.valve_delay_s", "sensor.latency_s"],
        {"n_starts": 1, "use_pressure": False, "max_nfev": 8},
    ),
    "default-7": (T7, 6, None, {"n_starts": 2, "seed": 1}),
    "five-determined": (T5, 6, list(T5), {"n_starts": 2, "seed": 1}),
    "pressures-mode": (TP, 4, None, {"mode": "pressures", "n_starts": 1}),
}  # fmt: skip


def run_case(name: str, folder: Path) -> None:
    true, cycles, keys, kw = CASES[name]
    cfg = TwinConfig().with_overrides(true | {"sensor.noise_std_rad": NOISE_RAD, "sensor.seed": 3})
    path = write_cycle_log(cfg, cycles, folder / f"{name}.csv")
    t0 = time.perf_counter()
    res = calibrate(path, TwinConfig(), keys, **kw)
    c = res.counters
    print(f"## {name}: {cycles} cycles, {kw}: {time.perf_counter() - t0:.1f} s,"
          f" {c['twin_runs']} twin runs, {c['periods']} periods")  # fmt: skip
    print(f"validation free-run fit {res.fit_free_run_val_pct:.2f} % (nominal"
          f" {res.fit_nominal_val_pct:.2f} %)")  # fmt: skip
    print("| parameter | true | initial | estimate | std | (est - true) / std | determined |")
    print("|---|---|---|---|---|---|---|")
    for k, d in res.parameters().items():
        std = d["std"] or float("inf")
        tv = true.get(k, d["initial"])
        print(f"| {k} | {tv:.4g} | {d['initial']:.4g} | {d['value']:.5g} | {std:.2g} |"
              f" {(d['value'] - tv) / std:+.2f} | {d['determined']} |")  # fmt: skip
    for w in res.warnings:
        print("warning:", w)
    print()


def main(argv: list[str]) -> int:
    names = argv or list(CASES)
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            run_case(name, Path(tmp))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
