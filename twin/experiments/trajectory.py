"""The paper's figure 9 as an experiment: three chambers actuated and deactuated in turn.

Each phase inflates one chamber to the actuation pressure (pressure mode), holds it, then releases
it under a controller acting in that chamber's bending plane: the signed angle is the tilt
projected on the plane of the chamber being released, positive commands re-inflate it and
negative ones inflate the opposite chamber. The whole sequence runs once with plain exhaust and
once with impedance control, on the twin or the rig (``twin trajectory``); the 3D tip path and
per-deactuation metrics go to the recording and a PNG (``twin.figures.trajectory``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.experiments.episode import Commands, Controlled, Segment, run_episode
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
    n_ramp = max(1, round(spec.ramp_s / ts))
    segments: list[Segment] = []
    for c in spec.chambers:
        target = np.zeros(N_CHAMBERS)
        target[c] = spec.actuation_pressure_pa

        def inflate(j: int, target=target, c=c) -> tuple[Command, float]:
            # ramp the setpoint: a step would ring the body before it is released
            setpoint = target * min(1.0, (j + 1) / n_ramp)
            return Command.pressures(setpoint), float(setpoint[c])

        segments.append(Commands(n_inf, c, inflate))
        segments.append(Controlled(n_rel, c, make_controller(), record_signals=False))
    ep = run_episode(plant, InitialState(settle_s=0.5), segments, record_bodies=True)
    rec = ep.recorder
    phases: list[dict[str, Any]] = []
    for c, i0 in zip(spec.chambers, ep.starts[1::2], strict=True):
        i1 = min(i0 + n_rel, rec.k - 1)
        metrics = deactuation_metrics(rec.t[i0 : i1 + 1], rec.signed[i0 : i1 + 1])
        phases.append({"chamber": c, "release_index": i0, "end_index": i1, "metrics": metrics})
    return rec.record(ts, spec.chambers[0], phases[0]["release_index"], events=ep.events,
                      meta={"name": name, "phases": phases})  # fmt: skip
