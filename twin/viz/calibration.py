"""Rerun recording of a calibration: the measured angle and the calibrated and nominal twins'
free runs over the whole log, one plot in degrees (``record_series`` of ``twin.viz.record``); for
a per-chamber calibration also each chamber's in-plane and off-plane bend (two more plots)."""

from __future__ import annotations

import math
from pathlib import Path

from twin.calibration import CalibrationResult
from twin.viz.record import record_series

MEASURED, CALIBRATED, NOMINAL = "measured", "calibrated twin", "nominal twin"


def record_calibration(path: str | Path, result: CalibrationResult) -> Path:
    """``path`` (.rrd) with the three angle traces [deg] on the ``time`` timeline [s]."""
    deg = 180.0 / math.pi
    series = {
        MEASURED: (result.t, result.measured_rad * deg),
        CALIBRATED: (result.t, result.calibrated_rad * deg),
        NOMINAL: (result.t, result.nominal_rad * deg),
    }
    units = dict.fromkeys(series, "deg")
    # a per-chamber calibration: each log's in-plane and off-plane bend, measured vs calibrated
    several = len(result.per_log) > 1 or any("[" in k for k in result.values)
    for p in result.per_log if several else []:
        c = p["chamber"]
        for kind, label in (("measured", "measured"), ("calibrated", "calibrated twin")):
            series[f"chamber {c} {label}"] = (p["t"], p[kind] * deg)
            units[f"chamber {c} {label}"] = "deg in-plane"
            if f"perp_{kind}" in p:
                series[f"chamber {c} off-plane {label}"] = (p["t"], p[f"perp_{kind}"] * deg)
                units[f"chamber {c} off-plane {label}"] = "deg off-plane"
    return record_series(Path(path), series, units, "calibration")
