"""SMC (controllers.smc) against an ARX plant simulated here from eq. 2, no MuJoCo."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.arx_model import ArxModel
from controllers.base import MeasurementError, ModelError, NotResetError, ParameterError
from controllers.impedance import DiscreteImpedance, ImpedanceSpec
from controllers.smc import SmcController, SmcParams

DT = 0.02
R2D = 180.0 / math.pi
M_, B_, K_ = 1.0, 20.0, 500.0
C1, C2, C3 = M_ / DT**2, -2 * M_ / DT**2 - B_ / DT, M_ / DT**2 + B_ / DT + K_  # eq. 7 by hand
NO_CLIP = 1e12  # Pa


def plant_coeffs(order: str = "3,3") -> tuple[np.ndarray, np.ndarray]:
    """A stable, minimum-phase plant in SI (rad, Pa): oscillatory pole pair + a real pole."""
    if order == "3,3":
        den = np.polymul([1.0, -2 * 0.95 * math.cos(0.25), 0.95**2], [1.0, -0.6])
        return -den[1:], np.array([2e-7, 1e-7, 0.5e-7])
    if order == "1,1":
        return np.array([0.9]), np.array([1e-6])
    if order == "2,4":
        return np.array([1.5, -0.7]), np.array([3e-7, 1e-7, 5e-8, 2e-8])
    raise AssertionError(order)


class ArxPlant:
    """y(k+1) = sum A_i y(k-i) + sum B_j u(k-j) + d(k) in SI, started at rest (theta0, u0)."""

    def __init__(self, A: np.ndarray, B: np.ndarray, theta0: float, u0: float) -> None:
        self.A, self.B = [float(a) for a in A], [float(b) for b in B]
        self.y = [theta0] * len(A)  # y(k), y(k-1), ...
        self.u = [u0] * len(B)  # u(k-1), u(k-2), ...

    @property
    def theta(self) -> float:
        return self.y[0]

    def advance(self, u: float, d: float) -> None:
        self.u = [u, *self.u[:-1]]
        y_next = sum(a * y for a, y in zip(self.A, self.y, strict=True))
        y_next += sum(b * v for b, v in zip(self.B, self.u, strict=True)) + d
        self.y = [y_next, *self.y[:-1]]


def rest_input(A: np.ndarray, B: np.ndarray, theta0: float) -> float:
    """u0 holding theta0 at rest with d = 0."""
    return theta0 * (1.0 - float(np.sum(A))) / float(np.sum(B))


def run(ctl, A, B, theta0, refs, dist, u_scale: float = 1.0, feed_applied: bool = False):
    """Closed loop; refs(k) [rad], dist(k) [rad]; the plant applies u_scale * command."""
    u0 = rest_input(A, B, theta0)
    plant = ArxPlant(A, B, theta0, u0)
    ctl.reset(theta0, u0, theta_ref_rad=refs(0))
    th, us, sig, applied = [], [], [], []
    prev = None
    for k in range(len(dist)):
        th.append(plant.theta)
        u = ctl.step(plant.theta, refs(k + 1), **({"u_applied_prev": prev} if feed_applied else {}))
        us.append(u)
        sig.append(ctl.signals())
        prev = u_scale * u
        applied.append(u_scale * u)
        plant.advance(u_scale * u, dist[k])
    th.append(plant.theta)
    return np.array(th), np.array(us), sig, np.array(applied), u0


def model(A, B, **kw) -> ArxModel:
    kw.setdefault("residual_bound", 1e-4)
    return ArxModel(A=A, B=B, dt=DT, **kw)


# ---- exact tracking of the impedance with a constant disturbance -------------------------------
@pytest.mark.parametrize("order", ["3,3", "1,1", "2,4"])
def test_constant_disturbance_follows_impedance_exactly(order: str) -> None:
    A, B = plant_coeffs(order)
    ctl = SmcController(
        model(A, B),
        ImpedanceSpec(M_, B_, K_),
        SmcParams(variant="paper", p_max_pa=NO_CLIP, gain_ratio=0.0),
    )
    assert ctl.switching_gain == 0.0
    N = 100
    refs = lambda k: 0.05 * math.sin(2 * math.pi * 0.7 * k * DT)  # noqa: E731
    theta0, d = 0.3, 0.02
    th, *_ = run(ctl, A, B, theta0, refs, np.full(N, d))  # disturbance steps on at k = 0
    e = th - np.array([refs(k) for k in range(N + 1)])  # e(0..N)
    e = np.concatenate(([theta0 - refs(0)], e))  # e(-1): at rest, reference refs(0)
    terms = np.stack([C1 * e[:-2], C2 * e[1:-1], C3 * e[2:]])  # columns k = 0..N-1
    res = terms.sum(axis=0)  # s(k)
    scale = np.abs(terms).sum(axis=0).max()
    # the onset (d_hat(0) = d(-1) = 0) leaves s(0) = c3 d; from the next step on the identity holds
    assert res[0] == pytest.approx(C3 * d, rel=1e-9)
    np.testing.assert_allclose(res[1:], 0.0, atol=1e-9 * scale)


@pytest.mark.parametrize("order", ["3,3", "2,4"])
def test_one_period_input_delay_still_enforces_the_impedance(order: str) -> None:
    """A plant whose input is the PREVIOUS command (a pneumatic chamber that reaches its setpoint
    within a period): with input_delay=1 the SMC predicts one step ahead and, with a constant
    disturbance and G = 0, the error obeys eq. 7 exactly once the delay has passed."""
    A, B = plant_coeffs(order)
    p = SmcParams(variant="paper", p_max_pa=NO_CLIP, gain_ratio=0.0, input_delay=1)
    ctl = SmcController(model(A, B), ImpedanceSpec(M_, B_, K_), p)
    assert ctl.input_delay == 1
    theta0, d, N = 0.3, 0.02, 80
    u0 = rest_input(A, B, theta0)
    plant = ArxPlant(A, B, theta0, u0)
    ctl.reset(theta0, u0, theta_ref_rad=0.0)
    th, pending = [], u0
    for _ in range(N):
        th.append(plant.theta)
        u = ctl.step(plant.theta, 0.0, u_applied_prev=pending)  # v(k): the command of k-1
        plant.advance(pending, d)
        pending = u
    th.append(plant.theta)
    e = np.concatenate(([theta0], th))  # e(-1), e(0..N)
    terms = np.stack([C1 * e[:-2], C2 * e[1:-1], C3 * e[2:]])
    res, scale = terms.sum(axis=0), np.abs(terms).sum(axis=0).max()
    assert abs(res[1]) > 1e-3 * scale  # the delay costs the first steps: the check can fail
    np.testing.assert_allclose(res[3:], 0.0, atol=1e-9 * scale)


def test_input_delay_comes_from_the_model_file() -> None:
    A, B = plant_coeffs("3,3")
    m = ArxModel(A=A, B=B, dt=DT, residual_bound=1e-4, meta={"command_to_input_delay": 1})
    assert SmcController(m, ImpedanceSpec(M_, B_, K_)).input_delay == 1
    assert (
        SmcController(
            m, ImpedanceSpec(M_, B_, K_), SmcParams(variant="paper", input_delay=0)
        ).input_delay
        == 0
    )
    with pytest.raises(ParameterError, match=r"input_delay = 7 periods; allowed: an integer 0..5"):
        SmcParams(variant="paper", input_delay=7)


def test_first_steps_match_independent_recurrence() -> None:
    """Tracking error = the target impedance driven by s(0) = c3 d (an independent recurrence)."""
    A, B = plant_coeffs("3,3")
    ctl = SmcController(
        model(A, B),
        ImpedanceSpec(M_, B_, K_),
        SmcParams(variant="paper", p_max_pa=NO_CLIP, gain_ratio=0.0),
    )
    d, theta0, N = 0.01, 0.3, 60
    th, *_ = run(ctl, A, B, theta0, lambda k: 0.0, np.full(N, d))
    e = [theta0, theta0]  # e(-1), e(0)
    for k in range(N):
        s_k = C3 * d if k == 0 else 0.0  # s(k) = c3 (d(k) - d(k-1))
        e.append((s_k - C1 * e[-2] - C2 * e[-1]) / C3)
    np.testing.assert_allclose(th, e[1:], rtol=1e-9, atol=1e-12)


def test_units_and_offsets_give_the_same_commands() -> None:
    A, B = plant_coeffs("3,3")
    si = SmcController(
        model(A, B), ImpedanceSpec(M_, B_, K_), SmcParams(variant="paper", p_max_pa=NO_CLIP)
    )
    deg_kpa = ArxModel(
        A=A,
        B=B * R2D * 1e3,
        dt=DT,
        y_offset=3.0,
        u_offset=-2.5,
        y_unit="deg",
        u_unit="kPa",
        residual_bound=1e-4 * R2D,
    )
    other = SmcController(
        deg_kpa, ImpedanceSpec(M_, B_, K_), SmcParams(variant="paper", p_max_pa=NO_CLIP)
    )
    assert other.boundary_width == pytest.approx(si.boundary_width, rel=1e-12)
    N = 80
    dist = 1e-4 * np.sin(np.arange(N) * 0.3)
    refs = lambda k: 0.0  # noqa: E731
    th1, u1, sig1, *_ = run(si, A, B, 0.3, refs, dist)
    th2, u2, sig2, *_ = run(other, A, B, 0.3, refs, dist)
    np.testing.assert_allclose(th2, th1, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(u2, u1, rtol=1e-9, atol=1e-9 * np.abs(u1).max())
    np.testing.assert_allclose([s["s"] for s in sig2], [s["s"] for s in sig1], rtol=1e-6, atol=1e-9)


# ---- the G / delta rule and the bound on |s| ---------------------------------------------------
def test_rule_values() -> None:
    A, B = plant_coeffs("3,3")
    imp = ImpedanceSpec(M_, B_, K_)
    c = SmcController(
        model(A, B, residual_bound=2e-4), imp, SmcParams(variant="paper", gain_ratio=0.25)
    )
    W = C3 * 2 * 2e-4
    assert c.boundary_width == pytest.approx(W / 0.75, rel=1e-12)
    assert c.switching_gain == pytest.approx(0.25 * W / 0.75, rel=1e-12)
    assert c.s_bound == pytest.approx(c.boundary_width, rel=1e-12)
    half = SmcParams(variant="paper", gain_ratio=0.5)
    c = SmcController(model(A, B, residual_bound=None, noise_std=1e-4), imp, half)
    assert c.boundary_width == pytest.approx(C3 * 6e-4 / 0.5, rel=1e-12)
    c = SmcController(
        model(A, B),
        imp,
        SmcParams(variant="paper", disturbance_step_bound_rad=3e-5, gain_ratio=0.5),
    )
    assert c.disturbance_band == pytest.approx(C3 * 3e-5, rel=1e-12)
    assert c.u_sw_max_pa == pytest.approx(0.5 * 3e-5 / 0.5 / B[0], rel=1e-12)


def s_recurrence(s_meas, d, G, delta):
    """Independent closed loop: s(k) = c3 (d(k) - d(k-1)) - G sat(s(k-1) / delta), s(-1) = 0."""
    out, s_prev, d_prev = [], 0.0, 0.0
    for dk in d:
        out.append(C3 * (dk - d_prev) - G * float(np.clip(s_prev / delta, -1, 1)))
        s_prev, d_prev = out[-1], dk
    return np.array(out)


@pytest.mark.parametrize("kind", ["sine", "alternating"])
def test_bounded_disturbance_s_stays_in_boundary_layer(kind: str) -> None:
    A, B = plant_coeffs("3,3")
    rho = 0.05  # |d(k+1) - d(k)| <= rho Ts [rad]
    N = 300
    k = np.arange(N)
    if kind == "sine":
        w = 4.0  # rad/s; amplitude rho / w gives |d'| <= rho
        d = rho / w * np.sin(w * k * DT)  # d(-1) = 0: no jump at the start
    else:
        d = 0.5 * rho * DT * (-1.0) ** k  # worst case: d_tilde alternates +-rho Ts
    assert np.max(np.abs(np.diff(np.concatenate(([0.0], d))))) <= rho * DT * (1 + 1e-12)
    p = SmcParams(
        variant="paper", p_max_pa=NO_CLIP, disturbance_step_bound_rad=rho * DT, gain_ratio=0.5
    )
    ctl = SmcController(model(A, B), ImpedanceSpec(M_, B_, K_), p)
    delta, G = ctl.boundary_width, ctl.switching_gain
    assert delta == pytest.approx(C3 * rho * DT / 0.5, rel=1e-12) and G < delta
    _, _, sig, *_ = run(ctl, A, B, 0.3, lambda k: 0.0, d)
    s = np.array([x["s"] for x in sig[1:]])  # s(k-1) reported at step k -> s(0..N-2)
    np.testing.assert_allclose(
        s, s_recurrence(s, d, G, delta)[: N - 1], rtol=1e-6, atol=1e-9 * delta
    )
    assert np.max(np.abs(s)) <= delta * (1 + 1e-9)
    tail = np.abs(s[N // 2 :])
    if kind == "alternating":  # the bound is attained: s -> +-W / (1 - a) = delta
        assert tail.min() >= 0.99 * delta
    else:  # slowly varying d_tilde: s -> c3 d_tilde / (1 + a), well inside the layer
        assert 0.9 * (C3 * rho * DT) / 1.5 <= tail.max() <= 1.05 * (C3 * rho * DT) / 1.5


def test_gain_above_boundary_width_chatters() -> None:
    A, B = plant_coeffs("3,3")
    rho, N = 0.05, 200
    d = rho / 4.0 * np.sin(4.0 * np.arange(N) * DT)
    W = C3 * rho * DT
    delta = 2 * W
    G = 2 * delta  # deliberately bad: G > delta
    p = SmcParams(
        variant="paper",
        p_max_pa=NO_CLIP,
        disturbance_step_bound_rad=rho * DT,
        switching_gain=G,
        gain_ratio=0.5,
    )
    ctl = SmcController(model(A, B), ImpedanceSpec(M_, B_, K_), p)
    assert ctl.boundary_width == pytest.approx(delta) and ctl.switching_gain == pytest.approx(G)
    _, _, sig, *_ = run(ctl, A, B, 0.3, lambda k: 0.0, d)
    s = np.array([x["s"] for x in sig[1:]])
    tail = s[20:]
    assert np.all(np.sign(tail[1:]) == -np.sign(tail[:-1]))  # alternates every step
    assert np.all(np.abs(np.abs(tail) - G) <= W * (1 + 1e-9))  # magnitude G +- W


# ---- clipping and the applied input --------------------------------------------------------
@pytest.mark.parametrize("allow_negative", [True, False])
def test_clipped_input_enters_disturbance_estimate(allow_negative: bool) -> None:
    A, B = plant_coeffs("3,3")
    p_max = 20e3
    ctl = SmcController(
        model(A, B),
        ImpedanceSpec(M_, B_, K_),
        SmcParams(variant="paper", p_max_pa=p_max, allow_negative=allow_negative),
    )
    N = 80
    d = 1e-3 * np.sin(np.arange(N) * 0.2)
    th, u, sig, _, u0 = run(ctl, A, B, 0.3, lambda k: 0.0, d)
    u_cmd = np.array([x["u_cmd"] for x in sig])
    lo = -p_max if allow_negative else 0.0
    assert np.all((u >= lo) & (u <= p_max))
    np.testing.assert_allclose(u, np.clip(u_cmd, lo, p_max), rtol=0, atol=1e-9)
    clipped = np.nonzero(np.abs(u_cmd - u) > 1.0)[0]
    assert clipped.size >= 3
    # independent d_hat(k) = theta(k) - sum A_i theta(k-1-i) - sum B_j u(k-1-j), histories at rest
    n, m = len(A), len(B)
    th_h = np.concatenate((np.full(n, th[0]), th))  # index n + k is theta(k)
    u_app = np.concatenate((np.full(m, u0), u))
    u_raw = np.concatenate((np.full(m, u0), u_cmd))
    dh = np.array([x["d_hat"] for x in sig])
    for k in range(1, N):
        pred = sum(A[i] * th_h[n + k - 1 - i] for i in range(n))
        ref = th[k] - pred - sum(B[j] * u_app[m + k - 1 - j] for j in range(m))
        assert dh[k] == pytest.approx(ref, rel=1e-9, abs=1e-12)
        if k - 1 in clipped:  # the unclipped command would have given a different estimate
            wrong = th[k] - pred - sum(B[j] * u_raw[m + k - 1 - j] for j in range(m))
            assert abs(wrong - dh[k]) > 1e3 * (1e-9 * abs(ref) + 1e-12)  # distinguishable
        assert dh[k] == pytest.approx(d[k - 1], rel=1e-6, abs=1e-10)  # = true d(k-1)


def test_reported_applied_input_is_used() -> None:
    """A plant applying only 70 % of the command: with u_applied_prev, d_hat = d(k-1) exactly."""
    A, B = plant_coeffs("3,3")
    ctl = SmcController(
        model(A, B), ImpedanceSpec(M_, B_, K_), SmcParams(variant="paper", p_max_pa=NO_CLIP)
    )
    N = 50
    d = np.full(N, 2e-3)
    _, _, sig, *_ = run(ctl, A, B, 0.3, lambda k: 0.0, d, u_scale=0.7, feed_applied=True)
    np.testing.assert_allclose([x["d_hat"] for x in sig[1:]], d[:-1], rtol=1e-6)
    ctl2 = SmcController(
        model(A, B), ImpedanceSpec(M_, B_, K_), SmcParams(variant="paper", p_max_pa=NO_CLIP)
    )
    _, _, sig2, *_ = run(ctl2, A, B, 0.3, lambda k: 0.0, d, u_scale=0.7)
    assert np.max(np.abs([x["d_hat"] - 2e-3 for x in sig2[1:]])) > 1e-3  # without: biased


# ---- refusals and input checks -------------------------------------------------------------
@pytest.mark.parametrize(
    ("kw", "pattern"),
    [
        ({"B": [0.0, 1e-7, 1e-7]}, r"model\.B\[0\] = 0\.0"),
        ({"B_std": [1e-7, 1e-8, 1e-8]}, r"model\.B\[0\] = 2e-07 with B_std\[0\]"),
        ({"delay": 1}, r"model\.delay = 1"),
        ({"B": [1e-7, 3e-7]}, r"model\.B zeros max \|z\| = 3"),
        ({"y_unit": "mrad"}, r"model\.y_unit = 'mrad'"),
        ({"residual_bound": None}, r"model\.residual_bound = None"),
    ],
)
def test_refuses_bad_models(kw: dict, pattern: str) -> None:
    A, B = plant_coeffs("3,3")
    args = {"A": A, "B": B, "dt": DT, "residual_bound": 1e-4, **kw}
    with pytest.raises(ModelError, match=pattern):
        SmcController(ArxModel(**args), ImpedanceSpec(M_, B_, K_))


def test_refuses_mismatched_dt_and_bad_params() -> None:
    A, B = plant_coeffs("3,3")
    mdl = model(A, B)
    with pytest.raises(ParameterError, match=r"dt = 0\.01 s differs from model\.dt = 0\.02"):
        SmcController(mdl, ImpedanceSpec(M_, B_, K_), dt=0.01)
    with pytest.raises(ParameterError, match=r"impedance\.dt = 0\.01 s differs"):
        SmcController(mdl, ImpedanceSpec(M_, B_, K_).discretize(0.01))
    with pytest.raises(ParameterError, match=r"gain_ratio = 1\.0; allowed: \[0\.0, 1\.0\)"):
        SmcParams(variant="paper", gain_ratio=1.0)
    with pytest.raises(ParameterError, match=r"p_max_pa = -1\.0 Pa"):
        SmcParams(variant="paper", p_max_pa=-1.0)
    assert isinstance(ModelError("x"), ValueError)
    c = SmcController(mdl, DiscreteImpedance(C1, C2, C3, DT), dt=DT)  # matching dt is fine
    assert c.dt == DT


@pytest.mark.parametrize(
    ("theta", "ref", "name"),
    [
        (math.nan, 0.0, "theta_rad = nan"),
        (math.inf, 0.0, "theta_rad = inf"),
        (math.radians(95), 0.0, "theta_rad = 1.65"),
        (0.1, math.nan, "theta_ref_next_rad = nan"),
        (0.1, -2.0, "theta_ref_next_rad = -2.0"),
    ],
)
def test_bad_measurements_raise(theta: float, ref: float, name: str) -> None:
    A, B = plant_coeffs("3,3")
    ctl = SmcController(model(A, B), ImpedanceSpec(M_, B_, K_))
    ctl.reset(0.2)
    with pytest.raises(MeasurementError, match=name) as info:
        ctl.step(theta, ref)
    assert "90 deg" in str(info.value)
    assert math.isfinite(ctl.step(0.2, 0.0))  # still usable after the error


def test_reset_and_applied_input_checks() -> None:
    A, B = plant_coeffs("3,3")
    ctl = SmcController(model(A, B), ImpedanceSpec(M_, B_, K_))
    with pytest.raises(NotResetError, match="reset"):
        ctl.step(0.1, 0.0)
    with pytest.raises(MeasurementError, match="theta0_rad = nan"):
        ctl.reset(math.nan)
    with pytest.raises(MeasurementError, match="u0_pa = inf"):
        ctl.reset(0.1, math.inf)
    ctl.reset(0.1)
    with pytest.raises(MeasurementError, match="u_applied_prev = nan"):
        ctl.step(0.1, 0.0, u_applied_prev=math.nan)
    ctl2 = SmcController(
        model(A, B), ImpedanceSpec(M_, B_, K_), SmcParams(variant="paper", theta_limit_rad=0.2)
    )
    ctl2.reset(0.1)
    with pytest.raises(MeasurementError, match=r"\|theta_rad\| <= 0\.2 rad"):
        ctl2.step(0.25, 0.0)
