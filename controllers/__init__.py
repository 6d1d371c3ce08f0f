"""softtwin controllers, numpy only: the same code runs on the twin, the rig and a microcontroller.

May import: numpy and the standard library only, never ``twin`` (tests/test_architecture.py).
"""

from controllers.arx_model import ArxModel, ArxModelError
from controllers.base import (
    Controller,
    ControllerError,
    MeasurementError,
    ModelError,
    NotResetError,
    ParameterError,
)
from controllers.chamber_map import ChamberMap
from controllers.impedance import DiscreteImpedance, ImpedanceSpec
from controllers.open_loop import OpenLoop, OpenLoopParams
from controllers.pid import PidController, PidParams
from controllers.registry import (
    CONTROLLERS,
    ControllerSpec,
    available,
    build_controller,
    build_from_config,
)
from controllers.smc import SmcController, SmcParams
from controllers.ziegler_nichols import (
    UltimateGain,
    UltimateGainError,
    ZnGains,
    analyse_oscillation,
    find_ultimate_gain,
    zn_gains,
)

__all__ = [
    "CONTROLLERS",
    "ArxModel",
    "ArxModelError",
    "ChamberMap",
    "Controller",
    "ControllerError",
    "ControllerSpec",
    "DiscreteImpedance",
    "ImpedanceSpec",
    "MeasurementError",
    "ModelError",
    "NotResetError",
    "OpenLoop",
    "OpenLoopParams",
    "ParameterError",
    "PidController",
    "PidParams",
    "SmcController",
    "SmcParams",
    "UltimateGain",
    "UltimateGainError",
    "ZnGains",
    "analyse_oscillation",
    "available",
    "build_controller",
    "build_from_config",
    "find_ultimate_gain",
    "zn_gains",
]
