"""Trial of MuJoCo's ``mujoco.sysid`` on the calibration problem (docs/calibration.md).

mujoco.sysid edits an MjSpec and rolls out ``mujoco.rollout`` with recorded actuator ``ctrl``.
The twin's chamber gas, valves and regulator are Python between physics steps, so the only part
it can express is the body driven by the MEASURED chamber pressures (ctrl = gauge pressure [Pa],
linearly interpolated from the log's 20 ms samples to the 1 ms physics step). This script fits
E, beta and the plate mass that way on a twin-made log (true values known) and prints the
estimates, the toolbox's confidence intervals, the rollouts it needed and the time, beside
``twin.calibration.calibrate`` in pressure mode on the same log.

    python scripts/calibration_sysid_trial.py
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import sysid

from twin.calibration import calibrate, load_log
from twin.calibration.synthetic import write_cycle_log
from twin.physics.body import build_mjcf
from twin.physics.config import TwinConfig
from twin.plant import CHAMBER_SPACING_RAD

TRUE = {"body.youngs_modulus_pa": 80e3, "body.damping_beta_s": 0.018, "body.plate_mass_kg": 0.013}


def main() -> int:
    base = TwinConfig()
    true_cfg = base.with_overrides(
        TRUE | {"sensor.noise_std_rad": math.radians(0.2), "sensor.seed": 3}
    )
    tmp = Path(tempfile.mkdtemp())
    path = write_cycle_log(true_cfg, 4, tmp / "log.csv")
    log = load_log(path)

    spec = mujoco.MjSpec.from_string(build_mjcf(base))
    joints = [j for j in spec.joints if j.name.startswith("bend")]
    k0 = {j.name: np.array(j.stiffness) for j in joints}
    plate = spec.body("plate")
    m0, i0 = float(plate.mass), np.array(plate.inertia)
    e0, b0 = base.body.youngs_modulus_pa, base.body.damping_beta_s

    params = sysid.ParameterDict()
    params.add(sysid.Parameter("E", e0, e0 / 10, e0 * 10))
    params.add(sysid.Parameter("beta", b0, b0 / 10, b0 * 10))
    params.add(sysid.Parameter("plate_mass", m0, m0 / 10, m0 * 10))

    def build_model(p: sysid.ParameterDict, s: mujoco.MjSpec) -> mujoco.MjModel:
        scale = float(p["E"].value[0]) / e0
        for j in s.joints:
            if j.name in k0:
                j.stiffness = k0[j.name] * scale
                j.damping = k0[j.name] * scale * float(p["beta"].value[0])
        pl = s.body("plate")
        mass = float(p["plate_mass"].value[0])
        pl.mass, pl.inertia = mass, i0 * mass / m0
        return s.compile()

    model = spec.compile()
    # ctrl = measured gauge pressures; sample k + 1 measures what period k drove
    t = log.t
    control = sysid.TimeSeries.from_control_names(t, log.pressure_pa, model)
    measured = sysid.TimeSeries.from_custom_map(t[1:], log.angle_rad[1:, None], ["angle"])
    quat_adr = model.sensor("imu_quat").adr[0]
    away = log.chamber * CHAMBER_SPACING_RAD + math.pi

    def modify_residual(p, pred, meas, mdl, return_pred_all, state=None, **_):
        w, x, y, z = pred.data[:, quat_adr : quat_adr + 4].T
        nx, ny = 2 * (x * z + w * y), 2 * (y * z - w * x)  # plate normal, as sensor.py
        ang = np.arctan2(np.hypot(nx, ny), 1 - 2 * (x * x + y * y))
        ang = ang * np.cos(np.arctan2(ny, nx) - away)
        pred_ts = sysid.TimeSeries.from_custom_map(pred.times, ang[:, None], ["angle"])
        pred_ts = pred_ts.resample(meas.times)
        res = (meas.data - pred_ts.data).ravel() / float(np.std(meas.data))
        return res, pred_ts, meas

    initial = sysid.create_initial_state(model, model.qpos0)
    seqs = [sysid.ModelSequences("twin", spec, "log", initial, control, measured, True)]
    n_rollouts = [0]

    def counting_build(p, s):
        n_rollouts[0] += 1
        return build_model(p, s)

    residual_fn = sysid.build_residual_fn(
        models_sequences=seqs, build_model=counting_build, modify_residual=modify_residual
    )
    for optimizer in ("scipy", "mujoco"):
        n_rollouts[0] = 0
        t0 = time.perf_counter()
        opt, res = sysid.optimize(params.copy(), residual_fn, optimizer=optimizer, verbose=False)
        wall = time.perf_counter() - t0
        r, *_ = residual_fn(opt.as_vector(), opt)
        _, half = sysid.calculate_intervals(r, res.jac)
        print(f"mujoco.sysid ({optimizer}): {wall:.1f} s, {n_rollouts[0]} model builds/rollouts")
        for (name, key), v, h in zip(
            [("E", "body.youngs_modulus_pa"), ("beta", "body.damping_beta_s"),
             ("plate_mass", "body.plate_mass_kg")], opt.as_vector(), half, strict=True,
        ):  # fmt: skip
            print(f"  {name:10s} true {TRUE[key]:.5g} est {v:.5g} 95% half-width {h:.2g}"
                  f" error {(v - TRUE[key]) / TRUE[key]:+.2%}")  # fmt: skip
    t0 = time.perf_counter()
    ours = calibrate(path, base, list(TRUE), mode="pressures", n_starts=1)
    print(f"twin.calibration (pressures mode): {time.perf_counter() - t0:.1f} s,"
          f" {ours.counters['twin_runs']} twin runs")  # fmt: skip
    for key, d in ours.parameters().items():
        print(f"  {key:24s} true {TRUE[key]:.5g} est {d['value']:.5g} std {d['std']:.2g}"
              f" error {(d['value'] - TRUE[key]) / TRUE[key]:+.2%}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
