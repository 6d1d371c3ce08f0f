"""Build controllers by name ("open", "smc", "pid") from flat keyword parameters.

``CONTROLLERS`` maps a name to a ``ControllerSpec`` (a factory plus the keys it accepts), so a
CLI or a config file can do ``build_controller(cfg["name"], dt=Ts, model=arx, **cfg["params"])``
without if/elif chains. Keys are the fields of the parameter dataclasses (units in their names
or beside the fields):

* ``open``: ``OpenLoopParams`` fields except ``dt``;
* ``pid``: ``PidParams`` fields except ``dt``; or, instead of ``k1``, ``k2`` and
  ``gain_pa_per_rad_s``, the ZN pair ``ku`` [Pa/rad] and ``tu_s`` [s] (``zn_gains``);
* ``smc``: the impedance ``m``, ``b``, ``k_bar`` (``ImpedanceSpec``) plus ``SmcParams`` fields
  (variants "robust", "paper": ``SmcController``), or with ``variant="tracking"`` the fields
  of ``TrackingParams`` (``TrackingSmc``, whose model is from the signed command); needs
  ``model`` (an ``ArxModel``) whose ``dt`` must equal ``dt``.

Unknown keys raise ``ParameterError`` naming them and the allowed keys.
Imports numpy (through the controllers) and the standard library only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from controllers.arx_model import ArxModel
from controllers.base import Controller, ParameterError
from controllers.impedance import ImpedanceSpec
from controllers.open_loop import OpenLoop, OpenLoopParams
from controllers.pid import PidController, PidParams
from controllers.smc import SmcController, SmcParams
from controllers.smc_tracking import TrackingParams, TrackingSmc
from controllers.ziegler_nichols import zn_gains


def _keys(cls: type, exclude: tuple[str, ...] = ("dt",)) -> frozenset[str]:
    return frozenset(f.name for f in dataclasses.fields(cls) if f.name not in exclude)


@dataclass(frozen=True)
class ControllerSpec:
    """How to build one kind of controller."""

    name: str
    description: str
    keys: frozenset[str]  # accepted keyword parameters
    needs_model: bool
    build: Callable[[float, ArxModel | None, dict[str, Any]], Controller]


def _build_open(dt: float, model: ArxModel | None, p: dict[str, Any]) -> Controller:
    return OpenLoop(OpenLoopParams(dt=dt, **p))


def _build_pid(dt: float, model: ArxModel | None, p: dict[str, Any]) -> Controller:
    p = dict(p)
    if "ku" in p or "tu_s" in p:
        if "ku" not in p or "tu_s" not in p:
            raise ParameterError(
                f"pid ZN keys = {sorted(k for k in p if k in ('ku', 'tu_s'))};"
                " allowed: both ku and tu_s"
            )
        clash = sorted(k for k in ("k1", "k2", "gain_pa_per_rad_s") if k in p)
        if clash:
            raise ParameterError(
                f"pid keys {clash} given with ku/tu_s; allowed: one of the two sets"
            )
        return PidController(zn_gains(p.pop("ku"), p.pop("tu_s")).pid_params(dt, **p))
    return PidController(PidParams(dt=dt, **p))


_IMPEDANCE_KEYS = _keys(ImpedanceSpec, ())


def _build_smc(dt: float, model: ArxModel | None, p: dict[str, Any]) -> Controller:
    if model is None:
        raise ParameterError("model = None; allowed: an ArxModel (the smc needs one)")
    missing = sorted(_IMPEDANCE_KEYS - set(p))
    if missing:
        raise ParameterError(f"smc keys missing = {missing}; allowed: m, b, k_bar all given")
    imp = ImpedanceSpec(**{k: p[k] for k in _IMPEDANCE_KEYS})
    rest = {k: v for k, v in p.items() if k not in _IMPEDANCE_KEYS}
    cls = TrackingParams if rest.get("variant") == "tracking" else SmcParams
    wrong = sorted(set(rest) - _keys(cls, ()))
    if wrong:
        raise ParameterError(
            f"smc variant {rest.get('variant', 'robust')!r} parameters {wrong} unknown;"
            f" allowed: {sorted(_keys(cls, ()) | _IMPEDANCE_KEYS)}"
        )
    if cls is TrackingParams:
        return TrackingSmc(model, imp, TrackingParams(**rest), dt=dt)
    return SmcController(model, imp, SmcParams(**rest), dt=dt)


CONTROLLERS: dict[str, ControllerSpec] = {
    "open": ControllerSpec(
        "open",
        "open loop: every chamber exhausted (command 0 Pa)",
        _keys(OpenLoopParams),
        False,
        _build_open,
    ),
    "pid": ControllerSpec(
        "pid",
        "PID with deadband and brake-only rule (eq. 17)",
        _keys(PidParams) | {"ku", "tu_s"},
        False,
        _build_pid,
    ),
    "smc": ControllerSpec(
        "smc",
        "discrete sliding-mode impedance controller (eqs. 3, 11-13, 15)",
        _IMPEDANCE_KEYS | _keys(SmcParams, ()) | _keys(TrackingParams, ()),
        True,
        _build_smc,
    ),
}


def available() -> list[str]:
    """Names accepted by ``build_controller``."""
    return sorted(CONTROLLERS)


def build_controller(
    name: str, *, dt: float, model: ArxModel | None = None, **params: Any
) -> Controller:
    """A controller of kind ``name`` with control period ``dt`` [s] and keyword ``params``."""
    spec = CONTROLLERS.get(name)
    if spec is None:
        raise ParameterError(f"controller name = {name!r}; allowed: {available()}")
    unknown = sorted(set(params) - spec.keys)
    if unknown:
        raise ParameterError(f"{name} parameters {unknown} unknown; allowed: {sorted(spec.keys)}")
    return spec.build(dt, model, dict(params))


def build_from_config(
    cfg: Mapping[str, Any], *, dt: float, model: ArxModel | None = None
) -> Controller:
    """``build_controller(cfg["name"], dt=dt, model=model, **cfg.get("params", {}))``."""
    if "name" not in cfg:
        raise ParameterError(f"config keys = {sorted(cfg)}; allowed: must include 'name'")
    return build_controller(str(cfg["name"]), dt=dt, model=model, **dict(cfg.get("params", {})))
