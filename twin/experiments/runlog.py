"""A run's time series in memory and in its run folder.

In memory everything is SI (s, rad, Pa). Files are for people: the CSV names its units in the
column names (deg, kPa), metrics go to ``metrics.json``, the config to ``config.toml``.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin.plant import N_CHAMBERS

RAD2DEG = 180.0 / math.pi
PA2KPA = 1e-3

# CSV columns: (column name with unit, RunRecord attribute, scale from SI to the file's unit)
SCALAR_COLUMNS: list[tuple[str, str, float]] = [
    ("time_s", "t_s", 1.0),
    ("angle_deg", "angle_rad", RAD2DEG),
    ("direction_deg", "direction_rad", RAD2DEG),
    ("signed_angle_deg", "signed_angle_rad", RAD2DEG),
    ("reference_deg", "reference_rad", RAD2DEG),
    ("command_kpa", "command_pa", PA2KPA),
    ("fresh", "fresh", 1.0),
    ("sample_age_s", "sample_age_s", 1.0),
]
PRESSURE_COLUMNS = [f"p{i}_kpa" for i in range(N_CHAMBERS)]
VALVE_COLUMNS = [f"valve{i}" for i in range(N_CHAMBERS)]  # 1 inflate, 2 hold, 3 exhaust
TIMING_COLUMNS = ("valves_since_s", "valve_changes")  # RunRecord attributes = column names
IMPEDANCE_COLUMN = "impedance_reference_deg"  # written when the run has an eq. 7 target


@dataclass
class RunRecord:
    """Samples of one run at the control period, plus optional body poses for 3D views.

    ``chamber`` is the chamber whose bending plane defines ``signed_angle_rad`` (the one released).
    ``controller_signals`` holds extra per-sample signals of the controller in SI
    (e.g. ``{"smc_s": ..., "smc_dhat_rad": ...}``), written as extra CSV columns.
    """

    dt: float  # control period [s]
    chamber: int
    t_s: np.ndarray  # (T,) [s]
    angle_rad: np.ndarray  # (T,)
    direction_rad: np.ndarray  # (T,)
    signed_angle_rad: np.ndarray  # (T,)
    reference_rad: np.ndarray  # (T,) the setpoint the controller regulates to; NaN: none acts
    command_pa: np.ndarray  # (T,) the controller's signed pressure command [Pa] (0 open loop)
    pressure_pa: np.ndarray  # (T, 6) applied chamber gauge pressures [Pa]
    valve_state: np.ndarray  # (T, 6) ValveState ints
    fresh: np.ndarray  # (T,) bool
    sample_age_s: np.ndarray  # (T,) [s]
    release_index: int = 0  # sample at which the chamber was released
    controller_signals: dict[str, np.ndarray] = field(default_factory=dict)
    impedance_reference_rad: np.ndarray | None = None  # (T,) eq. 7 free response, if any
    body_pos: np.ndarray | None = None  # (T, n_bodies, 3) world positions [m]
    body_quat: np.ndarray | None = None  # (T, n_bodies, 4) world orientations, wxyz
    body_names: list[str] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)  # (t [s], text)
    # a rig's board (protocol v3): when it applied each row's valve states, on t_s's clock [s],
    # and its count of valve changes (u8, wraps); columns written only when present
    valves_since_s: np.ndarray | None = None
    valve_changes: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)  # plant, controller, status, ...

    def __len__(self) -> int:
        return int(self.t_s.size)

    def write_csv(self, path: str | Path) -> Path:
        path = Path(path)
        extra = sorted(self.controller_signals)
        # the columns a run has only sometimes: a v3 board's timing, an eq. 7 target
        optional = [(c, getattr(self, c)) for c in TIMING_COLUMNS if getattr(self, c) is not None]
        if self.impedance_reference_rad is not None:
            optional.append((IMPEDANCE_COLUMN, self.impedance_reference_rad * RAD2DEG))
        header = [c[0] for c in SCALAR_COLUMNS] + PRESSURE_COLUMNS + VALVE_COLUMNS
        header += [c for c, _ in optional] + extra
        with path.open("w", newline="") as fh:
            fh.write(f"# softtwin run; control period {self.dt} s; chamber {self.chamber};")
            fh.write(f" release sample {self.release_index}\n")
            w = csv.writer(fh, lineterminator="\n")  # one line ending with the header
            w.writerow(header)
            for k in range(len(self)):
                row: list[Any] = [
                    _fmt(float(getattr(self, attr)[k]) * scale) for _, attr, scale in SCALAR_COLUMNS
                ]
                row += [_fmt(float(p) * PA2KPA) for p in self.pressure_pa[k]]
                row += [int(v) for v in self.valve_state[k]]
                row += [_fmt(float(a[k])) for _, a in optional]
                row += [_fmt(float(self.controller_signals[e][k])) for e in extra]
                w.writerow(row)
        return path


def _fmt(x: float) -> str:
    return "nan" if math.isnan(x) else f"{x:.9g}"


def write_json(path: str | Path, obj: Any) -> Path:
    path = Path(path)
    path.write_text(json.dumps(obj, indent=2, default=json_default) + "\n")
    return path


def json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
