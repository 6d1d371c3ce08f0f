"""Controllers by name (controllers.registry), the open loop and the common API."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.arx_model import ArxModel
from controllers.base import Controller, MeasurementError, NotResetError, ParameterError
from controllers.open_loop import OpenLoop, OpenLoopParams
from controllers.pid import PidController
from controllers.registry import CONTROLLERS, available, build_controller, build_from_config
from controllers.smc import SmcController
from controllers.ziegler_nichols import zn_gains

DT = 0.02


def arx() -> ArxModel:
    return ArxModel(A=[0.9], B=[1e-6], dt=DT, residual_bound=1e-4)


def test_build_each_by_name_and_common_api() -> None:
    assert available() == ["open", "pid", "smc"]
    built = {
        "open": build_controller("open", dt=DT),
        "pid": build_controller("pid", dt=DT, k1=1.0, k2=0.5, gain_pa_per_rad_s=1e4),
        "smc": build_controller("smc", dt=DT, model=arx(), m=1.0, b=20.0, k_bar=500.0),
    }
    assert isinstance(built["open"], OpenLoop)
    assert isinstance(built["pid"], PidController)
    assert isinstance(built["smc"], SmcController)
    for c in built.values():
        assert isinstance(c, Controller) and c.dt == DT
        c.reset(0.2, 0.0)
        u = c.step(0.2, 0.0)
        assert math.isfinite(u) and isinstance(c.signals(), dict)
    assert built["open"].step(0.1, 0.0) == 0.0


def test_pid_from_zn_pair_and_config() -> None:
    c = build_controller("pid", dt=DT, ku=1000.0, tu_s=0.4, epsilon_rad_s=0.1)
    gain, k1, k2 = zn_gains(1000.0, 0.4).sigma_form()
    assert (c.params.gain_pa_per_rad_s, c.params.k1, c.params.k2) == (gain, k1, k2)
    assert c.params.epsilon_rad_s == 0.1
    c2 = build_from_config(
        {"name": "smc", "params": {"m": 1, "b": 25, "k_bar": 500}}, dt=DT, model=arx()
    )
    assert c2.impedance.c3 == pytest.approx(1 / DT**2 + 25 / DT + 500)


@pytest.mark.parametrize(
    ("name", "kw", "pattern"),
    [
        ("lqr", {}, r"controller name = 'lqr'; allowed: \['open', 'pid', 'smc'\]"),
        ("pid", {"k1": 1.0, "kd": 2.0}, r"pid parameters \['kd'\] unknown"),
        ("pid", {"ku": 1.0}, "both ku and tu_s"),
        ("smc", {"m": 1.0, "b": 2.0, "k_bar": 3.0}, "model = None"),
        ("smc", {"m": 1.0, "b": 2.0, "model": arx()}, r"missing = \['k_bar'\]"),
    ],
)
def test_bad_requests(name: str, kw: dict, pattern: str) -> None:
    model = kw.pop("model", None)
    with pytest.raises(ParameterError, match=pattern):
        build_controller(name, dt=DT, model=model, **kw)


def test_smc_dt_mismatch_through_registry() -> None:
    with pytest.raises(ParameterError, match=r"dt = 0\.01 s differs from model\.dt"):
        build_controller("smc", dt=0.01, model=arx(), m=1.0, b=20.0, k_bar=500.0)


def test_registry_keys_match_parameter_fields() -> None:
    assert {"k1", "k2", "gain_pa_per_rad_s", "ku", "tu_s"} <= CONTROLLERS["pid"].keys
    assert {"m", "b", "k_bar", "p_max_pa", "gain_ratio"} <= CONTROLLERS["smc"].keys
    assert "dt" not in CONTROLLERS["open"].keys


def test_open_loop_checks_inputs() -> None:
    c = OpenLoop(OpenLoopParams(dt=DT, theta_limit_rad=0.5))
    with pytest.raises(NotResetError):
        c.step(0.0, 0.0)
    c.reset(0.3)
    for bad in (np.nan, np.inf, 0.6):
        with pytest.raises(MeasurementError, match=r"theta_rad = .*\|theta_rad\| <= 0\.5 rad"):
            c.step(bad, 0.0)
    with pytest.raises(MeasurementError, match="theta0_rad"):
        c.reset(float("nan"))
    with pytest.raises(ParameterError, match=r"theta_limit_rad = 0\.0"):
        OpenLoopParams(dt=DT, theta_limit_rad=0.0)
