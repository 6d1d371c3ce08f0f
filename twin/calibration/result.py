"""The outcome of a calibration and its files: ``config.toml`` and ``calibration.json``.

``config.toml`` is ``TwinConfig.to_toml()`` of the calibrated twin, which ``--config`` reads back.
``to_json()`` is the ``--json`` dict (SI values)::

    {"parameters": {"section.key": {"value": v, "std": s, "initial": v0, "determined": b,
                                    "std_robust": s_r, "interval_95": [lo, hi]}},
     "uncertainty": {"std": "local: s^2 (J^T J)^-1 ...", "std_robust": method, "blocks": G},
     "fit_free_run_val_pct": x, "fit_nominal_val_pct": y, "config": "path",
     "undetermined": [keys], "warnings": [lines]}
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin.calibration.identifiability import Identifiability
from twin.experiments.runlog import write_json
from twin.physics.config import TwinConfig


def fit_percent(y: np.ndarray, y_hat: np.ndarray) -> float:
    """100 (1 - ||y - y_hat|| / ||y - mean y||) [%]."""
    den = float(np.linalg.norm(y - np.mean(y)))
    return float("nan") if den == 0 else 100.0 * (1.0 - float(np.linalg.norm(y - y_hat)) / den)


@dataclass
class CalibrationResult:
    config: TwinConfig  # calibrated twin (latency snapped to what the config accepts)
    initial_config: TwinConfig
    values: dict[str, float]  # fitted SI values (latency unsnapped)
    initial: dict[str, float]
    identifiability: Identifiability
    fit_free_run_val_pct: float
    fit_nominal_val_pct: float
    fit_free_run_est_pct: float
    split_index: int  # first validation sample
    t: np.ndarray  # (N,) log times [s]
    measured_rad: np.ndarray  # (N,) log angle
    calibrated_rad: np.ndarray  # (N,) calibrated twin, free run
    nominal_rad: np.ndarray  # (N,) initial twin, free run
    counters: dict[str, Any]
    mode: str
    log_name: str
    latency_written_s: float | None = None
    sample_age_median_s: float | None = None  # the log's median recorded sample age [s]
    starts: list[dict] = field(default_factory=list)
    config_path: Path | None = None
    per_log: list[dict] = field(default_factory=list)  # each log's traces (engine._traces)
    structure_check: dict[str, Any] = field(default_factory=dict)  # residual whiteness etc.
    structure_ranking: list[dict[str, Any]] = field(default_factory=list)  # --structure

    @property
    def warnings(self) -> list[str]:
        return self.identifiability.warnings

    def parameters(self) -> dict[str, dict[str, Any]]:
        """``{key: {"value", "std", "initial", "determined"}}`` (SI). A parameter the data do not
        determine gets ``std`` None: its value is only one point of a combination that fits (the
        linearised std stays in ``calibration.json`` under ``identifiability``)."""
        ident = self.identifiability
        out = {}
        for i, key in enumerate(ident.keys):
            s = float(ident.std[i])
            known = bool(ident.determined[i]) and math.isfinite(s)
            out[key] = {
                "value": self.values[key],
                "std": s if known else None,
                "initial": self.initial[key],
                "determined": bool(ident.determined[i]),
            }
            if ident.std_robust is not None:
                sr = float(ident.std_robust[i])
                out[key]["std_robust"] = sr if known and math.isfinite(sr) else None
                out[key]["interval_95"] = list(ident.interval_95[i])
        return out

    def latency_parts(self) -> dict[str, float] | None:
        """The fitted sensor latency split at the recorded sample age [s]: ``before_age_s`` (on a
        rig: the sensor's own delay and the Bluetooth transit, before the board had the sample;
        on a twin's log 0, its age being the whole delay) and ``sample_age_median_s`` (on a rig:
        how long the board held the sample before its telemetry, set by the sensor's phase
        against the board's period, so it differs from run to run). None when the latency was
        not fitted or the log records no sample age."""
        lat = self.values.get("sensor.latency_s")
        if lat is None or self.sample_age_median_s is None:
            return None
        age = self.sample_age_median_s
        return {"latency_s": lat, "before_age_s": lat - age, "sample_age_median_s": age}

    def to_json(self) -> dict[str, Any]:
        parts = self.latency_parts()
        return {
            "parameters": self.parameters(),
            **({"latency": parts} if parts is not None else {}),
            "fit_free_run_val_pct": self.fit_free_run_val_pct,
            "fit_nominal_val_pct": self.fit_nominal_val_pct,
            "config": None if self.config_path is None else str(self.config_path),
            "undetermined": [k for k, p in self.parameters().items() if not p["determined"]],
            "warnings": list(self.warnings),
            "structure_check": dict(self.structure_check),
            **({"structure": self.structure_ranking} if self.structure_ranking else {}),
            "twin_runs": int(self.counters.get("twin_runs", 0)),
            "uncertainty": {
                "std": "local: s^2 (J^T J)^-1, one residual variance per channel (white residuals)",
                "std_robust": self.identifiability.METHOD,
                "blocks": self.identifiability.blocks,
                "interval_95": "value +- t(0.975, G-1) sqrt(robust + consider covariance of the"
                " structure the twin leaves out: chamber area/radius/wall deviations, twice the"
                " segments, shear, sensor bias; twin.calibration.structure)"
                if self.identifiability.std_structure is not None
                else "value +- t(0.975, G-1) robust std",
                **(
                    {"consider_priors": self.identifiability.consider_priors}
                    if self.identifiability.consider_priors is not None
                    else {}
                ),
            },
        }

    def to_full_dict(self) -> dict[str, Any]:
        """``calibration.json``: the --json dict plus correlations, counters and starts."""
        return {
            **self.to_json(),
            "fit_free_run_est_pct": self.fit_free_run_est_pct,
            "log": self.log_name,
            "mode": self.mode,
            "split_sample": self.split_index,
            "latency_written_s": self.latency_written_s,
            "identifiability": self.identifiability.to_dict(),
            "counters": self.counters,
            "starts": self.starts,
            "logs": [
                {
                    "name": p["name"],
                    "chamber": p["chamber"],
                    "fit_free_run_val_pct": p["fit_val_pct"],
                }
                for p in self.per_log
            ],
        }

    def write(self, folder: str | Path) -> dict[str, Path]:
        """Write ``config.toml`` and ``calibration.json`` into ``folder``."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.config_path = folder / "config.toml"
        self.config_path.write_text(self.config.to_toml())
        js = write_json(folder / "calibration.json", self.to_full_dict())
        return {"config": self.config_path, "calibration": js}
