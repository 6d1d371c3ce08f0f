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
from twin.rig.protocol.image import pid_image, smc_image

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
