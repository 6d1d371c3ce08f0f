"""ARX system identification for softtwin (Khan and Li 2024, eq. 2): pure numpy/scipy.

y(k+1) = sum_{i<n} A_i y(k-i) + sum_{j<m} B_j v(k-delay-j) in deviation variables, SI units
(y [rad], u [Pa]); the product is a :class:`controllers.arx_model.ArxModel`.

May import: numpy, scipy, ``controllers``, ``twin.plant`` and ``twin.experiments.runlog`` (the
run CSV columns). Never mujoco, ``twin.cli``, ``twin.viz``, ``twin.figures`` or ``twin.rig``.
"""

from twin.ident.data import IdentData, IdentificationError, from_arrays, operating_point, split
from twin.ident.excitation import (
    Schedule,
    cycle_schedule,
    make_schedule,
    prbs_schedule,
    steps_schedule,
)
from twin.ident.fit import FitResult, fit_arx
from twin.ident.logs import from_record, load_log
from twin.ident.regressors import build_regressors, required_samples
from twin.ident.report import format_table, identification_dict, selected_model
from twin.ident.select import Selection, grid_search
from twin.ident.simulate import fit_percent, predict, simulate
from twin.ident.validate import evaluate, whiteness

__all__ = [
    "FitResult",
    "IdentData",
    "IdentificationError",
    "Schedule",
    "Selection",
    "build_regressors",
    "cycle_schedule",
    "evaluate",
    "fit_arx",
    "fit_percent",
    "format_table",
    "from_arrays",
    "from_record",
    "grid_search",
    "identification_dict",
    "load_log",
    "make_schedule",
    "operating_point",
    "prbs_schedule",
    "predict",
    "required_samples",
    "selected_model",
    "simulate",
    "split",
    "steps_schedule",
    "whiteness",
]
