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
        if name == "smc" and model is None:
            model = self.arx_model()
        if name == "pid" and not set(PID_GAIN_KEYS) <= set(p):
            if self.tuning is None:
                self._say("PID gains not all given: Ziegler-Nichols tuning on the twin")
            zn = self.ziegler_nichols()[1]
            for key, value in zn.pid_params(cfg.sim.control_period_s).__dict__.items():
                if key in PID_GAIN_KEYS:
                    p.setdefault(key, value)
        return build_controller(name, dt=cfg.sim.control_period_s, model=model, **p)
