"""The paper's figure 9 as an experiment: three chambers actuated and deactuated in turn.

Each phase inflates one chamber to the actuation pressure (pressure mode), holds it, then releases
it under a controller acting in that chamber's bending plane: the signed angle is the tilt
projected on the plane of the chamber being released, positive commands re-inflate it and
negative ones inflate the opposite chamber. The whole sequence runs once with plain exhaust and
once with impedance control, on the twin or the rig (``twin trajectory``); the 3D tip path and
per-deactuation metrics go to the recording and a PNG (``twin.figures.trajectory``).

Each release also reports its off-plane amplitude: the largest tilt out of the released chamber's
bending plane (``off_plane_deg``, the angle's component across the plane) and, on the twin, the
largest excursion of the plate centre across that plane (``off_plane_mm``). The symmetric twin
stays in the plane up to the Cardan pair's residual; manufacturing deviations
(``body.chamber_area_deviation`` etc.) make the off-plane vibration of the paper's figure 9.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.experiments.episode import Commands, Controlled, Segment, run_episode
from twin.experiments.metrics import deactuation_metrics
from twin.experiments.runlog import RunRecord
from twin.plant import CHAMBER_SPACING_RAD, N_CHAMBERS, Command, InitialState, Plant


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
        tip = None if rec.pos is None else rec.pos[i0 : i1 + 1, -1, :]
        off = off_plane(c, rec.angle[i0 : i1 + 1], rec.direction[i0 : i1 + 1], tip)
        phases.append({"chamber": c, "release_index": i0, "end_index": i1, "metrics": metrics,
                       "off_plane": off})  # fmt: skip
    return rec.record(ts, spec.chambers[0], phases[0]["release_index"], events=ep.events,
                      meta={"name": name, "phases": phases})  # fmt: skip


def off_plane(chamber: int, angle_rad, direction_rad, tip_pos_m=None) -> dict[str, float]:
    """Largest departure from ``chamber``'s bending plane over the samples: ``off_plane_deg``
    the tilt component across the plane (signed, the sample of largest magnitude; positive
    toward +90 deg from the plane's azimuth), ``off_plane_mm`` the same for the plate centre's
    horizontal position (NaN without body positions)."""
    away = chamber * CHAMBER_SPACING_RAD + math.pi
    across = np.asarray(angle_rad) * np.sin(np.asarray(direction_rad) - away)
    k = int(np.argmax(np.abs(across)))
    out = {"off_plane_deg": math.degrees(float(across[k])), "off_plane_mm": math.nan}
    if tip_pos_m is not None:
        tip = np.asarray(tip_pos_m)
        side = -tip[:, 0] * math.sin(away) + tip[:, 1] * math.cos(away)
        k = int(np.argmax(np.abs(side)))
        out["off_plane_mm"] = float(side[k]) * 1e3
    return out
