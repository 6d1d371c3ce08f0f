"""The reachable impedances: how closely ANY command sequence within the actuator's range can
make the identified model follow a target impedance (eq. 7).

The tracking SMC's model (an ARX from the signed command, ``identify_command_model``) is linear,
so its response from the held state (angle theta0 under the command u0, released at k = 0) to
commands u(0..N-1) is y = y_free + G u: y_free the response with u = 0 from k = 0 on (the
history at rest: y = theta0, u = u0 before), G the lower-triangular matrix of its impulse
responses. The best any controller could do on the model is the bounded least-squares problem

    min_u  sum_{k=1..N} (y(k) - r(k))^2     subject to  -p_max <= u(k) <= p_max

(exactly solvable without the bounds: G is triangular with B_0 on its diagonal; with them
``scipy.optimize.lsq_linear``), r the eq. 7 free response from theta0 and N the samples of the
tracking window (1 s). ``best_tracking_rms_deg`` returns its RMS over k = 0..N (as
``metrics.impedance_tracking_rms_deg``). A target is *reachable* when that RMS is within
``REACHABLE_RMS_DEG``: the pressure range (both chambers, up to the supply) and the model's
dynamics can realise it. This ignores what the model does not know (the real robot's lag and
nonlinearity, the sensor), so a reachable target can still be missed by a real controller;
an unreachable one is missed by every controller.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controllers.arx_model import ArxModel
from controllers.impedance import ImpedanceSpec

REACHABLE_RMS_DEG = 1.0  # issue 20's tracking bound [deg]
WINDOW_S = 1.0  # the tracking window [s]


def _simulate(A: np.ndarray, B: np.ndarray, theta0: float, u0: float, u: np.ndarray) -> np.ndarray:
    """y(1..N) of the ARX from rest at theta0 under u0, with the commands u(0..N-1)."""
    n, m = A.size, B.size
    y = [theta0] * n
    uh = [u0] * (m - 1) + list(u)
    out = []
    for k in range(u.size):
        acc = sum(A[i] * y[-1 - i] for i in range(n))
        acc += sum(B[j] * uh[m - 1 + k - j] for j in range(m))
        y.append(acc)
        out.append(acc)
    return np.asarray(out)


def response_matrices(
    model: ArxModel, theta0_rad: float, u0_pa: float, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """(y_free (n,), G (n, n)): y(1..n) = y_free + G u(0..n-1) on ``model`` [rad, Pa]."""
    A = np.asarray(model.A, dtype=float)
    B = np.asarray(model.B, dtype=float)
    y_free = _simulate(A, B, theta0_rad, u0_pa, np.zeros(n))
    impulse = _simulate(A, B, 0.0, 0.0, np.r_[1.0, np.zeros(n - 1)])
    G = np.zeros((n, n))
    for j in range(n):
        G[j:, j] = impulse[: n - j]
    return y_free, G


def best_tracking_rms_deg(
    model: ArxModel,
    spec: ImpedanceSpec,
    theta0_rad: float,
    u0_pa: float,
    p_max_pa: float,
    window_s: float = WINDOW_S,
    matrices: tuple[np.ndarray, np.ndarray] | None = None,
) -> float:
    """The smallest eq. 7 tracking RMS [deg] over the first ``window_s`` [s] any commands in
    [-p_max, p_max] [Pa] give on ``model`` released from ``theta0_rad`` under ``u0_pa``."""
    from scipy.optimize import lsq_linear

    n = round(window_s / model.dt)
    y_free, G = matrices if matrices is not None else response_matrices(model, theta0_rad, u0_pa, n)
    r = spec.discretize(model.dt).free_response(theta0_rad, n)[1:]
    # G is lower triangular with B_0 on its diagonal: without bounds the target is met exactly
    u = np.linalg.solve(G, r - y_free)
    if np.max(np.abs(u)) <= p_max_pa:
        return 0.0
    scale = 1e-4  # commands in 10 kPa: a well-scaled problem
    res = lsq_linear(
        G / scale, r - y_free, bounds=(-p_max_pa * scale, p_max_pa * scale), method="bvls"
    )
    err = G @ (res.x / scale) + y_free - r
    return float(math.sqrt(float(np.sum(err**2)) / (n + 1)) * 180.0 / math.pi)


def reachable_grid(
    model: ArxModel,
    theta0_rad: float,
    u0_pa: float,
    p_max_pa: float,
    m_values: list[float],
    b_values: list[float],
    k_values: list[float],
) -> dict[str, Any]:
    """``best_tracking_rms_deg`` on the grid m x b x k_bar: {"m", "b", "k_bar" (the axes),
    "rms_deg" (len(m), len(b), len(k)), "reachable" (rms <= REACHABLE_RMS_DEG)}."""
    n = round(WINDOW_S / model.dt)
    mats = response_matrices(model, theta0_rad, u0_pa, n)
    rms = np.zeros((len(m_values), len(b_values), len(k_values)))
    for i, m in enumerate(m_values):
        for j, b in enumerate(b_values):
            for k, kb in enumerate(k_values):
                spec = ImpedanceSpec(m=m, b=b, k_bar=kb)
                rms[i, j, k] = best_tracking_rms_deg(
                    model, spec, theta0_rad, u0_pa, p_max_pa, matrices=mats
                )
    return {
        "m": list(m_values),
        "b": list(b_values),
        "k_bar": list(k_values),
        "rms_deg": rms,
        "reachable": rms <= REACHABLE_RMS_DEG,
        "theta0_deg": math.degrees(theta0_rad),
        "p_max_pa": p_max_pa,
    }
