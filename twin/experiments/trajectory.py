"""The paper's figure 9 as an experiment: three chambers actuated and deactuated in turn.

Each phase inflates one chamber to the actuation pressure (pressure mode), holds it, then releases
it under a controller acting in that chamber's bending plane: the signed angle is the tilt
projected on the plane of the chamber being released, positive commands re-inflate it and
negative ones inflate the opposite chamber. The whole sequence runs once with plain exhaust and
once with impedance control, on the twin or the rig (``twin trajectory``); the 3D tip path and
per-deactuation metrics go to the recording and a PNG (``twin.figures.trajectory``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers.chamber_map import ChamberMap
from twin.experiments.episode import (
    RunRecorder,
    controller_step,
    signed_pressure,
)
from twin.experiments.metrics import deactuation_metrics
from twin.experiments.runlog import RunRecord
from twin.plant import N_CHAMBERS, Command, InitialState, Plant


@dataclass(frozen=True)
class TrajectorySpec:
    """The sequence (SI units)."""

    chambers: tuple[int, ...] = (0, 2, 4)
    actuation_pressure_pa: float = 35e3
    inflate_s: float = 1.2  # pressure mode toward the actuation pressure, then held
    ramp_s: float = 0.5  # the setpoint rises linearly over this time
    release_s: float = 1.4  # under the controller

    def __post_init__(self) -> None:
        for c in self.chambers:
            if not 0 <= c < N_CHAMBERS:
                raise ValueError(f"chambers = {list(self.chambers)}; allowed: values 0..5")
        if not self.chambers:
            raise ValueError("chambers = []; allowed: at least one chamber")


def run_trajectory(plant: Plant, make_controller, spec: TrajectorySpec, *, name: str) -> RunRecord:
    """Run the sequence; ``make_controller()`` gives a fresh controller for each release."""
    ts = plant.control_period_s
    n_inf, n_rel = round(spec.inflate_s / ts), round(spec.release_s / ts)
    total = len(spec.chambers) * (n_inf + n_rel) + 1
    poses = plant.body_poses if plant.reports_body_poses else None
    rec = RunRecorder(total, poses()[0].shape[0] if poses else 0)
    phases: list[dict[str, Any]] = []
    events: list[tuple[float, str]] = []
    m = plant.reset(InitialState(settle_s=0.5))

    def record(m, chamber: int, u: float) -> None:
        rec.add(m, chamber, 0.0, u, {}, poses() if poses else None)

    try:
        for c in spec.chambers:
            target = np.zeros(N_CHAMBERS)
            target[c] = spec.actuation_pressure_pa
            n_ramp = max(1, round(spec.ramp_s / ts))
            for j in range(n_inf):
                # ramp the setpoint: a step would ring the body before it is released
                setpoint = target * min(1.0, (j + 1) / n_ramp)
                record(m, c, float(setpoint[c]))
                plant.write(Command.pressures(setpoint))
                plant.advance()
                m = plant.read()
            ctrl, cmap = make_controller(), ChamberMap(c)
            theta0 = m.signed_angle_rad(c)
            ctrl.reset(theta0, float(m.pressure_pa[c]))
            phases.append({"chamber": c, "release_index": rec.k})
            events.append((m.t_s, f"release chamber {c} at {math.degrees(theta0):.2f} deg"))
            feed, p_prev = ctrl.takes_applied_input, None
            for _ in range(n_rel):
                u = controller_step(ctrl, m, c, True, p_prev, feed=feed)
                record(m, c, u)
                plant.write(Command.pressures(cmap.pressures(u)))
                p_prev = signed_pressure(m.pressure_pa, c)
                plant.advance()
                m = plant.read()
        record(m, spec.chambers[-1], 0.0)
    except BaseException:
        plant.write(Command.exhaust_all())
        raise
    for ph in phases:
        i0 = ph["release_index"]
        i1 = min(i0 + n_rel, rec.k - 1)
        ph["end_index"] = i1
        ph["metrics"] = deactuation_metrics(rec.t[i0 : i1 + 1], rec.signed[i0 : i1 + 1])
    return rec.record(ts, spec.chambers[0], phases[0]["release_index"], events=events,
                      meta={"name": name, "phases": phases})  # fmt: skip
