"""Calibration of the twin to a run log (sim-to-real): plant-agnostic engine.

``calibrate(log, base_config, params)`` replays the log's own inputs (valve states, or measured
chamber pressures) through ``TwinPlant``s built from candidate configs and fits config keys
(default: Young's modulus, damping beta, plate mass, inflate/exhaust conductances, valve delay,
sensor latency) by bounded nonlinear least squares on the first 70 % of the cycles; the rest
validates (free-run fit %). Standard deviations and correlations come from the Jacobian at the
optimum; parameters the data cannot determine are flagged, never reported as known. No argparse,
no printing (a ``progress`` callback gets one-line messages), no plotting: ``twin calibrate`` is
a thin layer over :func:`calibrate` and :meth:`CalibrationResult.write`.

Method choice (measured, see docs/calibration.md): ``scipy.optimize.least_squares`` (TRF) with our
own parallel finite-difference Jacobian. ``mujoco.sysid`` (``mujoco[sysid]==4.0.1`` installs from
the index) parameterises an ``MjSpec`` and rolls out ``mujoco.rollout`` with actuator ``ctrl``
sequences; the twin's chamber gas, valves (conductances, valve delay) and regulator are Python
code between physics steps, so four of the seven default parameters cannot be expressed as spec
edits, and a ``custom_rollout`` that calls the twin bypasses everything the toolbox adds (its
threaded rollouts hold the GIL in the Python gas model). Its optimiser backends are scipy's
``least_squares`` and ``mujoco.minimize.least_squares``; its confidence intervals are the same
s^2 (J^T J)^-1 as ``identifiability`` (which adds per-channel variances and correlations).

Modules: ``log`` (read and check a run CSV), ``replay`` (inputs through a TwinPlant, latency by a
spline delay), ``parameters`` (keys, bounds from the config's ranges, normalised coordinates),
``fit`` (residual, parallel Jacobian, multi-start least squares), ``identifiability``,
``result`` (config.toml, calibration.json, the --json dict), ``engine`` (``calibrate``),
``synthetic`` (twin-made logs for tests), ``bench``.

May import: numpy, scipy, ``twin.plant``, ``twin.physics``, ``twin.ident`` (the log reader) and
``twin.experiments`` (run records); never the command line, the figures or the Rerun layer.
"""

from twin.calibration.engine import calibrate
from twin.calibration.log import CalibrationError, CalibrationLog, from_record, load_log
from twin.calibration.parameters import DEFAULT_KEYS, DEFAULT_KEYS_PRESSURES
from twin.calibration.result import CalibrationResult, fit_percent

__all__ = [
    "DEFAULT_KEYS",
    "DEFAULT_KEYS_PRESSURES",
    "CalibrationError",
    "CalibrationLog",
    "CalibrationResult",
    "calibrate",
    "fit_percent",
    "from_record",
    "load_log",
]
