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
# the robust region of the tracking SMC's feedback, on the identified model with the sensor's
# delay: a design outside it is warned about in one line (docs/control.md, "Margins")
MIN_GAIN_MARGIN = 2.0
MIN_PHASE_MARGIN_DEG = 30.0


def is_command_model(model: ArxModel | None) -> bool:
    """Whether ``model`` is an ARX from the signed command (the tracking SMC's kind)."""
    return model is not None and (model.meta or {}).get("command_to_input_delay", None) == 0


def hold_gain(model: ArxModel) -> float:
    """theta0 / u0 [rad/Pa] of the hold the command model was identified from (its meta
    "hold"; 0 when it has none: a model from an older file gets no hold correction)."""
    hold = (model.meta or {}).get("hold") or {}
    theta0, u0 = float(hold.get("theta0_rad", 0.0)), float(hold.get("u0_pa", 0.0))
    return theta0 / u0 if u0 > 0.0 and theta0 > 0.0 else 0.0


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

    def tracking_report(self, ctrl: Any) -> dict[str, float]:
        """Margins of a tracking SMC's feedback on its model (``TrackingSmc.margins``) and the
        best eq. 7 RMS [deg] any command within its range reaches on the model from the
        deactuation's hold (``twin.experiments.reachable``)."""
        from controllers.impedance import ImpedanceSpec
        from twin.experiments.reachable import best_tracking_rms_deg

        mg = ctrl.margins()
        model, d = ctrl.model, ctrl.impedance
        u0 = self.cfg.experiment.actuation_pressure_pa
        theta0 = u0 * float(sum(model.B)) / (1.0 - float(sum(model.A)))
        T = d.dt  # back from (c1, c2, c3) to (m, b, k_bar) with m = c1 T^2
        m = d.c1 * T * T
        b = -(d.c2 + 2.0 * d.c1) * T
        k_bar = d.c1 + d.c2 + d.c3
        spec = ImpedanceSpec(m=m, b=max(b, 0.0), k_bar=max(k_bar, 0.0))
        best = best_tracking_rms_deg(model, spec, theta0, u0, ctrl.params.p_max_pa)
        return {**mg, "best_tracking_rms_deg": best}

    def tracking_warnings(self, ctrl: Any) -> list[str]:
        """One line per way the tracking SMC's design is outside its robust region or its
        target outside the reachable set (empty when inside both)."""
        from twin.experiments.reachable import REACHABLE_RMS_DEG

        rep = self.tracking_report(ctrl)
        out = []
        if rep["gain_margin"] < MIN_GAIN_MARGIN or rep["phase_margin_deg"] < MIN_PHASE_MARGIN_DEG:
            out.append(
                f"warning: tracking SMC feedback margins {rep['gain_margin']:.2f} /"
                f" {rep['phase_margin_deg']:.0f} deg on the model (sensor delay"
                f" {rep['delay_periods']} periods); robust region: gain margin >="
                f" {MIN_GAIN_MARGIN:g} and phase margin >= {MIN_PHASE_MARGIN_DEG:g} deg"
            )
        if rep["best_tracking_rms_deg"] > REACHABLE_RMS_DEG:
            out.append(
                f"warning: target impedance not reachable: the best any command within the"
                f" supply gives on the model is {rep['best_tracking_rms_deg']:.2f} deg RMS"
                f" (allowed: <= {REACHABLE_RMS_DEG:g}; docs/img/reachable.png)"
            )
        return out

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
                p.setdefault("hold_gain_rad_per_pa", hold_gain(model))
            else:
                model = self.pressure_model()
        if name == "smc" and p["variant"] == "tracking":
            ctrl = build_controller(name, dt=cfg.sim.control_period_s, model=model, **p)
            for warning in self.tracking_warnings(ctrl):
                self._say(warning)
            return ctrl
        if name == "pid" and not set(PID_GAIN_KEYS) <= set(p):
            if self.tuning is None:
                self._say("PID gains not all given: Ziegler-Nichols tuning on the twin")
            zn = self.ziegler_nichols()[1]
            for key, value in zn.pid_params(cfg.sim.control_period_s).__dict__.items():
                if key in PID_GAIN_KEYS:
                    p.setdefault(key, value)
        return build_controller(name, dt=cfg.sim.control_period_s, model=model, **p)
