"""The reachable impedances (twin.experiments.reachable) against independent references: the
response matrices against a direct simulation, the bounded optimum against projected gradient
descent, and the design's one-line warnings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.arx_model import ArxModel
from controllers.impedance import ImpedanceSpec
from twin.experiments.design import ControllerDesign
from twin.experiments.reachable import (
    _simulate,
    best_tracking_rms_deg,
    reachable_grid,
    response_matrices,
)
from twin.physics.config import TwinConfig

A = (1.37, -0.57, 0.38, -0.31)
B = (1.7e-6, 9.6e-7)
DT = 0.02


def model() -> ArxModel:
    return ArxModel(A=np.array(A), B=np.array(B), dt=DT, residual_bound=1e-4,
                    meta={"command_to_input_delay": 0})  # fmt: skip


def test_response_matrices_superpose_to_the_simulated_response():
    rng = np.random.default_rng(1)
    u = rng.uniform(-4e4, 4e4, 30)
    y_free, G = response_matrices(model(), 0.6, 3e4, 30)
    direct = _simulate(np.array(A), np.array(B), 0.6, 3e4, u)
    np.testing.assert_allclose(y_free + G @ u, direct, rtol=1e-10, atol=1e-12)


def _projected_gradient_rms(G, target, bound, iters=60000):
    """min ||G u - target|| s.t. |u| <= bound by projected gradient (an independent solver)."""
    u = np.zeros(G.shape[1])
    step = 1.0 / np.linalg.norm(G, 2) ** 2
    for _ in range(iters):
        u = np.clip(u - step * G.T @ (G @ u - target), -bound, bound)
    return G @ u - target


def test_bounded_optimum_matches_projected_gradient():
    m = model()
    u0 = 3.3e4
    theta0 = u0 * sum(B) / (1 - sum(A))
    spec = ImpedanceSpec(1.0, 20.0, 3000.0)  # stiff: the bound is active
    best = best_tracking_rms_deg(m, spec, theta0, u0, 4e4)
    y_free, G = response_matrices(m, theta0, u0, 50)
    r = spec.discretize(DT).free_response(theta0, 50)[1:]
    scale = 1e-4
    err = _projected_gradient_rms(G / scale, r - y_free, 4e4 * scale)
    independent = math.sqrt(float(np.sum(err**2)) / 51) * 180 / math.pi
    assert best > 1.0  # not reachable within 1 deg
    assert best == pytest.approx(independent, rel=2e-3)
    # a soft target is met exactly (no bound active): 0 deg
    assert best_tracking_rms_deg(m, ImpedanceSpec(1.0, 25.0, 500.0), theta0, u0, 4e4) == 0.0


def test_reachable_set_shrinks_with_the_supply():
    m = model()
    u0 = 3.3e4
    theta0 = u0 * sum(B) / (1 - sum(A))
    args = ([1.0], [10.0, 30.0], [500.0, 1500.0, 3000.0])
    big = reachable_grid(m, theta0, u0, 8e4, *args)
    small = reachable_grid(m, theta0, u0, 4e4, *args)
    assert np.all(big["rms_deg"] <= small["rms_deg"] + 1e-9)
    assert np.sum(big["reachable"]) > np.sum(small["reachable"])


def test_the_design_warns_in_one_line_outside_the_reachable_set():
    said = []
    design = ControllerDesign(TwinConfig(), command_model=model(), progress=said.append)
    design.controller("smc", {"m": 1.0, "b": 25.0, "k_bar": 500.0})
    assert said == []
    design.controller("smc", {"m": 1.0, "b": 20.0, "k_bar": 3000.0})
    assert len(said) == 1 and said[0].startswith("warning: target impedance not reachable")
    said.clear()
    # a sensor 80 ms late: the feedback's margins fall outside the robust region
    design.controller("smc", {"m": 1.0, "b": 25.0, "k_bar": 500.0, "sensor_latency_s": 0.08})
    assert len(said) == 1 and "margins" in said[0] and "\n" not in said[0]


def test_the_design_takes_the_hold_gain_from_the_models_identification():
    held = model()
    held = ArxModel(A=held.A, B=held.B, dt=DT, residual_bound=1e-4,
                    meta={"command_to_input_delay": 0,
                          "hold": {"theta0_rad": 0.66, "u0_pa": 33000.0}})  # fmt: skip
    spec = {"m": 1.0, "b": 25.0, "k_bar": 500.0}
    ctrl = ControllerDesign(TwinConfig(), command_model=held).controller("smc", spec)
    assert ctrl.params.hold_gain_rad_per_pa == pytest.approx(0.66 / 33000.0, rel=1e-12)
    # a model without its hold (an older file): no correction
    plain = ControllerDesign(TwinConfig(), command_model=model()).controller("smc", spec)
    assert plain.params.hold_gain_rad_per_pa == 0.0
    plain.reset(0.7, 33000.0)
    assert plain.hold_ratio == 1.0


def test_the_figure_is_written(tmp_path):
    from twin.figures.reachable import write_reachable_figure

    m = model()
    grid = reachable_grid(m, 0.6, 3.1e4, 4e4, [1.0], [10.0, 30.0], [500.0, 3000.0])
    path = write_reachable_figure(tmp_path / "r.png", grid, "test")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000
