"""Rerun recording of a calibration: the measured angle and the calibrated and nominal twins'
free runs over the whole log, one plot in degrees (``record_series`` of ``twin.viz.record``)."""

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
    return record_series(Path(path), series, dict.fromkeys(series, "deg"), "calibration")
