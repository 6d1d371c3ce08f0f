"""Reference for the on-board controllers (firmware/softtwin_rig/controller.c, protocol v2).

``smc_image`` / ``pid_image`` (``twin.rig.protocol.image``) pack a Python controller into the image
the host uploads with CTRL_PARAMS (protocol doc sec. 8; ``st_smc_params``, ``st_pid_params``).
``render()`` writes ``controller.txt``: fixed angle (and applied-pressure) sequences and the
commands the Python controllers (float64) give for them, replayed by
``tests/test_firmware_controller.py`` against the C build (float32). The sequences come from
closed loops on plants that differ from the controllers' model (softer, lagging pressure,
sinusoidal disturbance, sensor noise, wire quantisation 0.01 deg), recorded once here.
Every input is a float32-representable number, as on the board, so that the comparison
measures the arithmetic only.

    PYTHONPATH=. python tests/vectors/generate.py      # rewrites tests/vectors/*.txt
"""

from __future__ import annotations

import math
import random
import struct

import numpy as np

from controllers.arx_model import ArxModel
from controllers.base import U_UNITS, Y_UNITS
from controllers.impedance import ImpedanceSpec
from controllers.pid import PidController, PidParams
from controllers.smc import SmcController, SmcParams
from controllers.smc_tracking import TrackingParams, TrackingSmc
from twin.rig.protocol.image import pid_image, smc_image, track_image

DT = 0.02
N_STEPS = 1000


def f32(x: float) -> float:
    """``x`` rounded to the nearest float32 (as a Python float)."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _smc(
    order: str, unit: str, delay: int, a_ratio: float, variant: str = "paper"
) -> tuple[SmcController, list, list]:
    """An SmcController on a stable minimum-phase model; returns it and the SI plant A, B."""
    if order == "3,3":
        den = np.polymul([1.0, -2 * 0.95 * math.cos(0.25), 0.95**2], [1.0, -0.6])
        A, B = list(-den[1:]), [2e-7, 1e-7, 0.5e-7]
    else:  # "2,4"
        A, B = [1.5, -0.7], [3e-7, 1e-7, 5e-8, 2e-8]
    if unit == "deg/kPa":
        ys, us = Y_UNITS["deg"], U_UNITS["kPa"]
        model = ArxModel(A=A, B=[b * ys / us for b in B], dt=DT, y_offset=3.0, u_offset=1.5,
                         y_unit="deg", u_unit="kPa", residual_bound=2e-4 * ys)  # fmt: skip
    else:
        model = ArxModel(A=A, B=B, dt=DT, residual_bound=2e-4)
    # paper: eqs. 3, 11-13, 15; robust: the default (reference model, d_hat mean and low-pass,
    # adaptive gain, deadband); "robust_steps": the robust steps without the reference model
    extra = {"reference_model": False} if variant == "robust_steps" else {}
    params = SmcParams(p_max_pa=40e3, gain_ratio=a_ratio, input_delay=delay,
                       variant="paper" if variant == "paper" else "robust", **extra)  # fmt: skip
    return SmcController(model, ImpedanceSpec(1.0, 20.0, 500.0), params), A, B


def record_smc(
    c: SmcController, A: list, B: list, seed: int, bias: float = 0.0
) -> tuple[tuple, list]:
    """Closed loop on a 20 % softer plant with a first-order pressure lag, a sinusoidal
    disturbance and sensor noise; returns the reset arguments and the step inputs
    (theta, theta_ref_next, u_applied_prev or None), all float32-exact. ``bias`` [rad] offsets
    the reference off the sensor's 0.01 deg grid: with the reference on it an angle can equal it
    and s be exactly 0, where the robust variant's test for a crossing, s(k-1) s(k-2) < 0, turns
    on the sign of a rounding residue (float64 and float32 then differ by a whole gain step)."""
    rng = random.Random(seed)
    theta0 = f32(0.45)
    u0 = f32(theta0 * (1.0 - sum(A)) / sum(B))
    ref0 = f32(bias)
    c.reset(theta0, u0, theta_ref_rad=ref0)
    y, v, p = [theta0] * len(A), [u0] * len(B), u0
    steps = []
    for k in range(N_STEPS):
        theta = f32(round((y[0] + rng.gauss(0.0, 2e-4)) / (math.pi / 18000)) * math.pi / 18000)
        ref = f32(bias + (0.1 * math.sin(2 * math.pi * 0.5 * k * DT) if k > 500 else 0.0))
        applied = f32(p) if c.input_delay else (f32(v[0]) if k else None)
        steps.append((theta, ref, applied))
        u = c.step(theta, ref, u_applied_prev=applied)
        p += 0.6 * (u - p)  # the chamber reaches 60 % of its setpoint in a period
        real = p if c.input_delay else u
        v = [real, *v[:-1]]
        d = 2e-3 * math.sin(2 * math.pi * 1.3 * k * DT)
        y_next = sum(a * yy for a, yy in zip(A, y, strict=True))
        y_next += 0.8 * sum(b * vv for b, vv in zip(B, v, strict=True)) + d
        y = [y_next, *y[:-1]]
    return (theta0, u0, ref0), steps


def record_pid(c: PidController, seed: int) -> tuple[tuple, list]:
    """Closed loop on a damped second-order bend driven by the command; float32-exact inputs."""
    rng = random.Random(seed)
    theta0 = f32(0.6)
    c.reset(theta0, theta_ref_rad=0.0)
    th, w, steps = theta0, 0.0, []
    for k in range(N_STEPS):
        theta = f32(th + rng.gauss(0.0, 3e-4))
        ref = f32(0.2 * math.sin(2 * math.pi * 0.3 * k * DT))
        steps.append((theta, ref, None))
        u = c.step(theta, ref)
        acc = -60.0 * th - 1.5 * w + 2e-4 * u
        w += DT * acc
        th = max(-1.5, min(1.5, th + DT * w))
    return (theta0, 0.0, 0.0), steps


def cases() -> list[tuple[str, str, bytes, tuple, list, list]]:
    """(name, kind, image, reset args, step inputs, Python commands) of every shared case."""
    out = []
    specs = [  # name, orders, units, input delay, gain ratio, seed, variant
        ("smc_3x3_si_d0", "3,3", "SI", 0, 0.8, 1, "paper"),
        ("smc_3x3_degkpa_d1", "3,3", "deg/kPa", 1, 0.8, 2, "paper"),
        ("smc_2x4_si_d2", "2,4", "SI", 2, 0.5, 3, "paper"),
        ("smc_robuststeps_3x3_degkpa_d1", "3,3", "deg/kPa", 1, 0.8, 6, "robust_steps"),
        ("smc_robuststeps_2x4_si_d0", "2,4", "SI", 0, 0.8, 7, "robust_steps"),
        ("smc_robust_3x3_degkpa_d1", "3,3", "deg/kPa", 1, 0.8, 8, "robust"),
        ("smc_robust_2x4_si_d0", "2,4", "SI", 0, 0.8, 9, "robust"),
        ("smc_robust_3x3_si_d2", "3,3", "SI", 2, 0.8, 10, "robust"),
    ]
    for name, order, unit, delay, a, seed, variant in specs:
        c, A, B = _smc(order, unit, delay, a, variant)
        reset, steps = record_smc(c, A, B, seed, 0.0 if variant == "paper" else 0.0123)
        c.reset(*reset[:2], theta_ref_rad=reset[2])  # replay: the commands for these inputs
        u = [c.step(t, r, u_applied_prev=ap) for t, r, ap in steps]
        out.append((name, "smc", smc_image(c), reset, steps, u))
    for name, brake, neg, seed in (("pid_brake", True, True, 4), ("pid_both", False, False, 5)):
        p = PidParams(dt=DT, k1=3.0, k2=4.0, gain_pa_per_rad_s=2e4, epsilon_rad_s=0.05,
                      brake_only=brake, allow_negative=neg, p_max_pa=40e3)  # fmt: skip
        c = PidController(p)
        reset, steps = record_pid(c, seed)
        c.reset(reset[0], theta_ref_rad=reset[2])
        u = [c.step(t, r) for t, r, _ in steps]
        out.append((name, "pid", pid_image(c), reset, steps, u))
    return out


def _track(preview: bool, latency_s: float, noise: float, span: int) -> tuple[TrackingSmc, list]:
    """A TrackingSmc on a command ARX (B(z) zero inside, or with ``preview`` outside, the unit
    circle: the planned feedforward); returns it and the plant's A, B (SI)."""
    den = np.polymul([1.0, -2 * 0.93 * math.cos(0.3), 0.93**2], [1.0, -0.5])
    A = list(-den[1:])
    B = [3e-7, 1e-6] if preview else [2e-6, 1e-6, 0.4e-6]  # zeros -3.3 / -0.25 +- 0.37j
    model = ArxModel(A=A, B=B, dt=DT, meta={"command_to_input_delay": 0})
    params = TrackingParams(p_max_pa=40e3, sensor_latency_s=latency_s, sensor_noise_std_rad=noise,
                            derivative_span=span)  # fmt: skip
    return TrackingSmc(model, ImpedanceSpec(1.0, 12.0, 40.0), params), A, B


def record_track(c: TrackingSmc, A: list, B: list, seed: int) -> tuple[tuple, list, list]:
    """Closed loop of the Python TrackingSmc on a 25 % weaker plant with a first-order pressure
    lag, a disturbance and quantised noisy sensing; returns the reset arguments, the measured
    angles and, from a SHADOW TrackingSmc stepped with theta = 0 (as the host does,
    twin.rig.host.onboard), the feedforward and target the board gets: all float32."""
    rng = random.Random(seed)
    theta0, u0 = f32(0.6), f32(20e3)
    c.reset(theta0, u0, theta_ref_rad=0.0)
    y, v, p = [theta0] * len(A), [u0] * len(B), u0
    thetas = []
    for k in range(N_STEPS):
        theta = f32(round((y[0] + rng.gauss(0.0, 3e-4)) / (math.pi / 18000)) * math.pi / 18000)
        thetas.append(theta)
        u = c.step(theta, 0.0)
        p += 0.7 * (u - p)
        v = [p, *v[:-1]]
        d = 3e-3 * math.sin(2 * math.pi * 0.8 * k * DT)
        y_next = sum(a * yy for a, yy in zip(A, y, strict=True))
        y_next += 0.75 * sum(b * vv for b, vv in zip(B, v, strict=True)) + d
        y = [y_next, *y[:-1]]
    shadow = TrackingSmc(c.model, c.impedance, c.params)
    shadow.reset(theta0, u0, theta_ref_rad=0.0)
    ff = []
    for _ in thetas:
        shadow.step(0.0, 0.0)
        sig = shadow.signals()
        ff.append((f32(sig["u_ff"]), f32(-sig["e"])))
    return (theta0, u0, 0.0), thetas, ff


def track_cases() -> list[tuple[str, bytes, tuple, list, list, list]]:
    """(name, image, reset args, angles, (u_ff, target) pairs, Python commands)."""
    out = []
    for name, preview, lat, noise, span, seed in (
        ("track_inverse_span2", False, 0.0, 0.0, 2, 11),
        ("track_preview_latency_span3", True, 0.03, 2e-4, 3, 12),
        ("track_inverse_latency_span1", False, 0.012, 1e-4, 1, 13),
    ):
        c, A, B = _track(preview, lat, noise, span)
        reset, thetas, ff = record_track(c, A, B, seed)
        c.reset(reset[0], reset[1], theta_ref_rad=reset[2])  # replay: the reference commands
        u = [c.step(t, 0.0) for t in thetas]
        out.append((name, track_image(c), reset, thetas, ff, u))
    return out


def render_track() -> str:
    """track.txt: the tracking SMC's feedback on the board (controller.c st_track_*) against
    the Python TrackingSmc (float64, the reference) on recorded closed loops."""
    lines = [
        "# case <name> <image hex> <theta0 rad> <u0 Pa> <theta_ref0 rad>",
        "# step <theta rad> <u_ff Pa (host shadow)> <target rad (host shadow)> <u Python Pa>",
    ]
    for name, image, reset, thetas, ff, u in track_cases():
        lines.append(f"case {name} {image.hex()} {reset[0]:.9g} {reset[1]:.9g} {reset[2]:.9g}")
        for t, (uf, tg), uk in zip(thetas, ff, u, strict=True):
            lines.append(f"step {t:.9g} {uf:.9g} {tg:.9g} {uk:.10g}")
    return "\n".join(lines) + "\n"


def render() -> str:
    """controller.txt; float32 inputs printed with 9 significant digits (exact round trip)."""
    lines = [
        "# case <name> <smc|pid> <image hex> <theta0 rad> <u0 Pa> <theta_ref0 rad>",
        "# step <theta rad> <theta_ref_next rad> <u_applied_prev Pa | -> <u Python float64 Pa>",
    ]
    for name, kind, image, reset, steps, u in cases():
        th0, u0, ref0 = reset
        lines.append(f"case {name} {kind} {image.hex()} {th0:.9g} {u0:.9g} {ref0:.9g}")
        for (t, r, ap), uk in zip(steps, u, strict=True):
            a = "-" if ap is None else format(ap, ".9g")
            lines.append(f"step {t:.9g} {r:.9g} {a} {uk:.10g}")
    return "\n".join(lines) + "\n"
