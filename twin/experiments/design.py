"""Controller design on a twin configuration, as an explicit object (no module-level caches).

A :class:`ControllerDesign` holds what a controller needs beyond the user's parameters: the ARX
model of the SMC (given, or identified on the twin on first use) and the Ziegler-Nichols result
of the PID (found by experiment on the twin on first use). Whoever owns the object decides how long
its results live; two objects on one configuration compute everything twice.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from controllers.arx_model import ArxModel
from controllers.base import Controller
from controllers.registry import build_controller
from controllers.ziegler_nichols import UltimateGain, ZnGains
from twin.physics.config import TwinConfig

PID_GAIN_KEYS = ("k1", "k2", "gain_pa_per_rad_s")
# The SMC law a design builds when its parameters name none: the tracking sliding mode
# (controllers.smc_tracking, docs/control.md); "robust" and "paper" stay selectable.
DEFAULT_SMC_VARIANT = "tracking"
SMC_VARIANTS = ("tracking", "robust", "paper")


def is_command_model(model: ArxModel | None) -> bool:
    """Whether ``model`` is an ARX from the signed command (the tracking SMC's kind)."""
    return model is not None and (model.meta or {}).get("command_to_input_delay", None) == 0


@dataclass
class ControllerDesign:
    """Design data for controllers of the twin ``cfg`` (SI units throughout).

    ``model``: the SMC's ARX model (None: identified on the twin when first needed);
    ``tuning``: (ultimate gain, ZN gains) (None: found on the twin when first needed);
    ``progress``: called with one line of text before a design experiment starts.
    """

    cfg: TwinConfig
    model: ArxModel | None = None
    tuning: tuple[UltimateGain, ZnGains] | None = None
    progress: Callable[[str], None] | None = None
    command_model: ArxModel | None = None  # the tracking SMC's (None: identified on first use)
    model_pressure: ArxModel | None = None  # robust / paper SMC's when ``model`` is a command one

    def _say(self, text: str) -> None:
        if self.progress:
            self.progress(text)

    def arx_model(self) -> ArxModel:
        """The SMC's model: the given one, or ``identify_default_model`` on this twin."""
        if self.model is None:
            from twin.experiments.identification import identify_default_model

            self._say("no --model given: identifying an ARX model on the twin first")
            self.model = identify_default_model(self.cfg)
        return self.model

    def pressure_model(self) -> ArxModel:
        """The robust / paper SMC's model (input: the measured pressure): ``model`` unless it
        is one from the signed command, else identified on this twin."""
        if self.model is not None and not is_command_model(self.model):
            return self.model
        if self.model is None:
            return self.arx_model()
        if self.model_pressure is not None:
            return self.model_pressure
        from twin.experiments.identification import identify_default_model

        self._say("the robust / paper SMC needs the measured-pressure model: identifying it")
        self.model_pressure = identify_default_model(self.cfg)
        return self.model_pressure

    def signed_command_model(self) -> ArxModel:
        """The tracking SMC's model: ``model`` if it is one from the signed command, else the
        given ``command_model``, else ``identify_command_model`` on this twin."""
        if is_command_model(self.model):
            return self.model  # type: ignore[return-value]
        if self.command_model is None:
            from twin.experiments.identification import identify_command_model

            self._say("identifying the tracking SMC's ARX model (signed command) on the twin")
            self.command_model = identify_command_model(self.cfg)
        return self.command_model

    def ziegler_nichols(self) -> tuple[UltimateGain, ZnGains]:
        """(Ku [Pa/rad] and Tu [s], classic ZN gains) of the P-loop experiment on this twin."""
        if self.tuning is None:
            from twin.experiments.tuning import tune_on_twin

            self.tuning = tune_on_twin(self.cfg)
        return self.tuning

    def zn_summary(self) -> dict[str, float]:
        """The ZN PID in sigma form (k1 [1/s], k2 [1/s^2], gain [Pa per rad/s]) with Ku and Tu."""
        ult, zn = self.ziegler_nichols()
        gain, k1, k2 = zn.sigma_form()
        return {
            "k1": k1,
            "k2": k2,
            "gain_pa_per_rad_s": gain,
            "ku_pa_per_rad": ult.ku,
            "tu_s": ult.tu_s,
        }

    def controller(
        self, name: str, params: dict[str, Any], *, allow_negative: bool = True
    ) -> Controller:
        """Controller ``name`` with ``params``; fills what is left out (SMC model, PID gains)."""
        cfg = self.cfg
        p = dict(params)
        if name in ("smc", "pid"):
            p.setdefault("p_max_pa", cfg.pneumatics.supply_pressure_pa)
            p.setdefault("allow_negative", allow_negative)
        model = self.model
        if name == "smc":
            p.setdefault("variant", DEFAULT_SMC_VARIANT)
            if p["variant"] == "tracking":
                model = self.signed_command_model()
                sensor = cfg.sensor  # what the design knows of its sensor: its age and noise
                p.setdefault("sensor_latency_s", sensor.latency_s)
                p.setdefault("sensor_noise_std_rad", sensor.noise_std_rad)
            else:
                model = self.pressure_model()
        if name == "pid" and not set(PID_GAIN_KEYS) <= set(p):
            if self.tuning is None:
                self._say("PID gains not all given: Ziegler-Nichols tuning on the twin")
            zn = self.ziegler_nichols()[1]
            for key, value in zn.pid_params(cfg.sim.control_period_s).__dict__.items():
                if key in PID_GAIN_KEYS:
                    p.setdefault(key, value)
        return build_controller(name, dt=cfg.sim.control_period_s, model=model, **p)
