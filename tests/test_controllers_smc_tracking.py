"""The tracking SMC (controllers.smc_tracking) against independent references: an exact ARX
plant simulated here by its own recurrence, the PD / saturation / deadband by hand, the
sensor-latency shift, the model checks, and the loop margins by a second method."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from controllers.arx_model import ArxModel
from controllers.base import ModelError, ParameterError
from controllers.impedance import ImpedanceSpec
from controllers.registry import build_controller
from controllers.smc_tracking import TrackingParams, TrackingSmc

DT = 0.02
A = (1.37, -0.57, 0.38, -0.31)  # close to the twin's identified command model
B = (1.7e-6, 9.6e-7)  # zero at -0.56: inside the unit circle


def model(A=A, B=B, delay=0) -> ArxModel:
    return ArxModel(
        A=np.array(A),
        B=np.array(B),
        dt=DT,
        residual_bound=1e-4,
        meta={"command_to_input_delay": delay},
    )


def at_rest_pressure(theta0: float) -> float:
    return theta0 * (1 - sum(A)) / sum(B)  # y = A y + B u at rest


def test_on_its_exact_model_without_feedback_the_plant_follows_eq7():
    theta0 = math.radians(30.0)
    imp = ImpedanceSpec(1.0, 20.0, 1000.0)
    p = TrackingParams(p_max_pa=1e9, damping_gain_pa_per_rad_s=0.0, command_deadband_pa=0.0)
    ctrl = TrackingSmc(model(), imp, p)
    u0 = at_rest_pressure(theta0)
    ctrl.reset(theta0, u0)
    y, u = [theta0] * 4, [u0, u0]
    for _ in range(60):
        cmd = ctrl.step(y[-1], 0.0)
        u.append(cmd)
        y.append(sum(a * y[-1 - i] for i, a in enumerate(A)) + B[0] * u[-1] + B[1] * u[-2])
    target = imp.discretize(DT).free_response(theta0, 60)
    np.testing.assert_allclose(y[3:], target, rtol=0, atol=1e-9)


def test_a_model_with_its_zero_outside_the_unit_circle_gets_a_bounded_preview_plan():
    # B_1 > B_0 (a regulator that does not reach the setpoint within the period: the board's):
    # the step-by-step inverse diverges as 2^k; the lifted least-squares plan stays bounded and
    # tracks the exact plant closely (an NMP zero forbids exact tracking from the first sample)
    Bn = (1e-6, 2e-6)
    theta0 = 0.5
    u0 = theta0 * (1 - sum(A)) / sum(Bn)
    imp = ImpedanceSpec(1.0, 25.0, 500.0)
    p = TrackingParams(p_max_pa=1e9, damping_gain_pa_per_rad_s=0.0, command_deadband_pa=0.0)
    ctrl = TrackingSmc(model(B=Bn), imp, p)
    ctrl.reset(theta0, u0)
    y, u = [theta0] * 4, [u0, u0]
    for _ in range(100):
        u.append(ctrl.step(y[-1], 0.0))
        y.append(sum(a * y[-1 - i] for i, a in enumerate(A)) + Bn[0] * u[-1] + Bn[1] * u[-2])
    err = np.asarray(y[3:54]) - imp.discretize(DT).free_response(theta0, 50)
    assert math.degrees(float(np.sqrt(np.mean(err**2)))) < 0.5
    assert max(abs(x) for x in u) <= 2 * u0  # bounded: no 2^k growth
    assert abs(y[-1]) < 1e-3  # at rest at the reference after the plan


def test_feedback_is_a_pd_inside_the_layer_and_bounded_outside():
    p = TrackingParams(
        p_max_pa=1e9,
        damping_gain_pa_per_rad_s=3000.0,
        surface_lambda_per_s=10.0,
        boundary_layer_rad_s=2.0,
        command_deadband_pa=0.0,
        derivative_span=1,
    )
    ctrl = TrackingSmc(model(), ImpedanceSpec(1.0, 25.0, 500.0), p)
    ctrl.reset(0.0, 0.0)  # the target stays at 0, u_ff = 0
    ctrl.step(0.01, 0.0)  # first step: no derivative yet, s = lambda e = 0.1 rad/s
    sig = ctrl.signals()
    assert sig["u_ff"] == pytest.approx(0.0, abs=1e-9)
    assert sig["s"] == pytest.approx(0.1, rel=1e-12)
    assert sig["u_sw"] == pytest.approx(-3000.0 * 0.1, rel=1e-12)  # k_d lambda e
    ctrl.step(0.02, 0.0)  # de = 0.5 rad/s, s = 0.5 + 0.2 = 0.7 rad/s
    assert ctrl.signals()["u_sw"] == pytest.approx(-3000.0 * 0.7, rel=1e-12)
    ctrl.step(0.2, 0.0)  # de = 9 rad/s: s = 11 > Phi = 2, u_sw = -K = -k_d Phi
    assert ctrl.signals()["u_sw"] == pytest.approx(-6000.0, rel=1e-12)


def test_deadband_and_clipping():
    p = TrackingParams(
        p_max_pa=5000.0,
        command_deadband_pa=800.0,
        derivative_span=1,
        surface_lambda_per_s=10.0,
        damping_gain_pa_per_rad_s=3000.0,
    )
    ctrl = TrackingSmc(model(), ImpedanceSpec(1.0, 25.0, 500.0), p)
    ctrl.reset(0.0, 0.0)
    assert ctrl.step(0.02, 0.0) == 0.0  # -3000 * 10 * 0.02 = -600 Pa: inside the band
    ctrl.reset(0.0, 0.0)
    assert ctrl.step(0.05, 0.0) == pytest.approx(-1500.0, rel=1e-12)  # beyond it
    ctrl.reset(0.0, 0.0)
    assert ctrl.step(0.5, 0.0) == -5000.0  # clipped at -p_max (the opposite chamber)
    # noise-aware band: 3.5 sigma_u, sigma_u = sigma sqrt(k_p^2 + 2 (k_d / (n T))^2)
    q = TrackingParams(
        sensor_noise_std_rad=0.0035, surface_lambda_per_s=16.7, damping_gain_pa_per_rad_s=3000.0
    )
    c = TrackingSmc(model(), ImpedanceSpec(1.0, 25.0, 500.0), q)
    kp, kd = 3000.0 * 16.7, 3000.0
    assert c.deadband_pa == pytest.approx(
        3.5 * 0.0035 * math.sqrt(kp**2 + 2 * (kd / 0.04) ** 2), rel=1e-12
    )


def test_sensor_latency_compares_with_the_target_of_the_samples_time():
    imp = ImpedanceSpec(1.0, 25.0, 500.0)
    r = imp.discretize(DT).free_response(0.5, 10)
    base = dict(p_max_pa=1e9, command_deadband_pa=0.0, derivative_span=1)
    late = TrackingSmc(model(), imp, TrackingParams(sensor_latency_s=0.03, **base))
    late.reset(0.5, at_rest_pressure(0.5))
    for _ in range(5):
        late.step(0.5, 0.0)
    # at k = 4 the sample is 1.5 periods old: e = theta - r(2.5), r linearly interpolated
    assert late.signals()["e"] == pytest.approx(0.5 - 0.5 * (r[2] + r[3]), rel=1e-12)


def test_models_it_cannot_use_are_refused_in_one_line():
    imp = ImpedanceSpec(1.0, 25.0, 500.0)
    with pytest.raises(ModelError, match="command_to_input_delay = 1; allowed: 0 and 0"):
        TrackingSmc(model(delay=1), imp)
    with pytest.raises(ModelError, match=r"zeros max \|z\| = 2"):
        TrackingSmc(model(B=(1e-6, 2e-6)), imp, TrackingParams(require_minimum_phase=True))
    with pytest.raises(ParameterError, match="derivative_span = 5"):
        TrackingParams(derivative_span=5)
    with pytest.raises(ParameterError, match="gain_ratio"):  # a robust-variant key
        build_controller("smc", dt=DT, model=model(), m=1, b=25, k_bar=500, variant="tracking",
                         gain_ratio=0.3)  # fmt: skip
    ctrl = build_controller("smc", dt=DT, model=model(), m=1, b=25, k_bar=500, variant="tracking")
    assert isinstance(ctrl, TrackingSmc)


def test_margins_against_root_found_crossovers():
    # the twin-like model, a feedback of k_p = 3000 x 16.7 Pa/rad, k_d = 3000 Pa/(rad/s) (the
    # default until issue 20's second round), derivative over two periods, and the bluetooth
    # sensor's 15 ms, rounded up to one period
    p = TrackingParams(
        sensor_latency_s=0.015, surface_lambda_per_s=16.7, damping_gain_pa_per_rad_s=3000.0
    )
    mg = TrackingSmc(model(), ImpedanceSpec(1.0, 25.0, 500.0), p).margins()
    assert mg["delay_periods"] == 1

    def loop(w: float) -> complex:
        z = complex(math.cos(w), math.sin(w))
        c = 3000.0 * 16.7 + 3000.0 * (1 - z**-2) / (2 * DT)
        plant = (B[0] / z + B[1] / z**2) / (1 - sum(a * z ** -(i + 1) for i, a in enumerate(A)))
        return c * plant / z

    w180 = brentq(lambda w: loop(w).imag, 0.8, 1.2)  # phase -167 deg at 0.8, +148 at 1.2
    assert loop(w180).real < 0
    assert mg["gain_margin"] == pytest.approx(1 / abs(loop(w180)), rel=2e-3)
    w1 = brentq(lambda w: abs(loop(w)) - 1.0, 0.3, 0.5)  # |L| 2.0 at 0.3, 0.98 at 0.5
    pm = 180.0 + math.degrees(math.atan2(loop(w1).imag, loop(w1).real))
    assert mg["phase_margin_deg"] == pytest.approx(pm, abs=0.2)
    assert 1.5 < mg["gain_margin"] < 5 and 30 < mg["phase_margin_deg"] < 90  # a sane design


def test_default_feedback_keeps_its_margins_with_the_bluetooth_delay():
    # the default k_p, k_d (issue 20, second round) on the twin-like model with the HC-05 link's
    # 15 ms, one period: the phase margin against root-found crossovers of the same loop
    p = TrackingParams(sensor_latency_s=0.015)
    kd, kp = p.damping_gain_pa_per_rad_s, p.kp_pa_per_rad
    mg = TrackingSmc(model(), ImpedanceSpec(1.0, 25.0, 500.0), p).margins()

    def loop(w: float) -> complex:
        z = complex(math.cos(w), math.sin(w))
        c = kp + kd * (1 - z**-2) / (2 * DT)
        plant = (B[0] / z + B[1] / z**2) / (1 - sum(a * z ** -(i + 1) for i, a in enumerate(A)))
        return c * plant / z

    grid = np.linspace(1e-3, math.pi, 20001)
    mags = np.array([abs(loop(w)) for w in grid])
    i = int(np.flatnonzero((mags[:-1] > 1.0) & (mags[1:] <= 1.0))[-1])  # the falling crossover
    w1 = brentq(lambda w: abs(loop(w)) - 1.0, grid[i], grid[i + 1])
    pm = 180.0 + math.degrees(math.atan2(loop(w1).imag, loop(w1).real))
    assert mg["phase_margin_deg"] == pytest.approx(pm, abs=0.2)
    assert pm >= 55.0  # the old default (k_d 3000, lambda 16.7): 50 deg on this model


def _stiffer_plant_run(kappa: float, hold_gain: float, steps: int = 60) -> tuple[list, float]:
    """Eq. 7 tracked without feedback on a plant kappa times as compliant as the model: the
    model's recurrence with the actuator's input reduced by a spring dk y, dk = (1/kappa - 1)
    / G (G the model's static gain), whose hold theta0 / u0 is kappa G (closed form)."""
    G = sum(B) / (1 - sum(A))
    dk = (1.0 / kappa - 1.0) / G
    theta0 = math.radians(30.0)
    u0 = theta0 / (kappa * G)  # the true plant's hold
    p = TrackingParams(
        p_max_pa=1e9,
        damping_gain_pa_per_rad_s=0.0,
        command_deadband_pa=0.0,
        hold_gain_rad_per_pa=hold_gain,
    )
    ctrl = TrackingSmc(model(), ImpedanceSpec(1.0, 20.0, 500.0), p)
    ctrl.reset(theta0, u0)
    y, v = [theta0] * 4, [u0 - dk * theta0] * 2  # v = u - dk y, the input the body feels
    for _ in range(steps):
        cmd = ctrl.step(y[-1], 0.0)
        y_next = sum(a * y[-1 - i] for i, a in enumerate(A)) + B[0] * v[-1] + B[1] * v[-2]
        # y_next depends on v(k) = u(k) - dk y(k+1): solve the implicit step in closed form
        y_next = (y_next - B[0] * v[-1] + B[0] * cmd) / (1.0 + B[0] * dk)
        v[-1] = cmd - dk * y_next
        y.append(y_next)
        v.append(0.0)
    return y[3:], ctrl.hold_ratio


def test_the_hold_gain_corrects_the_stiffness_the_model_misses():
    G = sum(B) / (1 - sum(A))
    target = ImpedanceSpec(1.0, 20.0, 500.0).discretize(DT).free_response(math.radians(30.0), 60)
    for kappa in (0.75, 1.3):
        y, ratio = _stiffer_plant_run(kappa, G)
        assert ratio == pytest.approx(kappa, rel=1e-12)
        np.testing.assert_allclose(y, target, rtol=0, atol=1e-9)
        # without the hold gain the same plant misses eq. 7 (the test can fail)
        y_off, ratio_off = _stiffer_plant_run(kappa, 0.0)
        assert ratio_off == 1.0
        assert np.max(np.abs(np.asarray(y_off) - target)) > math.radians(1.0)


def test_the_hold_ratio_is_projected_on_its_bounds():
    G = sum(B) / (1 - sum(A))
    p = TrackingParams(hold_gain_rad_per_pa=G, hold_ratio_min=0.8, hold_ratio_max=1.25)
    ctrl = TrackingSmc(model(), ImpedanceSpec(1.0, 20.0, 500.0), p)
    ctrl.reset(0.5, 0.5 / (3.0 * G))  # a hold three times as compliant
    assert ctrl.hold_ratio == 1.25
    ctrl.reset(0.5, 0.5 / (0.5 * G))
    assert ctrl.hold_ratio == 0.8
    ctrl.reset(0.5, 0.0)  # no hold command: nothing to learn from
    assert ctrl.hold_ratio == 1.0
    with pytest.raises(ParameterError, match="hold_ratio_max"):
        TrackingParams(hold_ratio_max=0.9)


def test_a_softer_robots_hold_softens_the_feedback_and_the_boards_image_follows():
    import struct

    from twin.rig.protocol.image import track_image

    G = sum(B) / (1 - sum(A))
    base = dict(p_max_pa=1e9, command_deadband_pa=0.0, derivative_span=1,
                damping_gain_pa_per_rad_s=3000.0, surface_lambda_per_s=10.0,
                boundary_layer_rad_s=2.0, hold_gain_rad_per_pa=G)  # fmt: skip
    for kappa, soften, k_expected in ((1.5, True, 4000.0), (0.8, True, 6000.0),
                                      (1.5, False, 6000.0)):  # fmt: skip
        ctrl = TrackingSmc(model(), ImpedanceSpec(1.0, 25.0, 500.0),
                           TrackingParams(hold_softens_feedback=soften, **base))  # fmt: skip
        ctrl.reset(0.5, 0.5 / (kappa * G))
        ctrl.step(0.51, 0.0)  # e = 0.01 rad against r(0) = 0.5, e' = 0: s = 0.1 rad/s
        assert ctrl.switching_gain_pa == pytest.approx(k_expected, rel=1e-12)
        assert ctrl.signals()["u_sw"] == pytest.approx(-k_expected * 0.1 / 2.0, rel=1e-12)
        k_image = struct.unpack_from("<f", track_image(ctrl), 24)[0]  # st_track_params.K
        assert k_image == pytest.approx(k_expected, rel=1e-6)
