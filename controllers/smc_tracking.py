"""Impedance tracking by sliding mode: model feedforward along eq. 7 plus a boundary layer.

The target (Khan and Li 2024, eq. 7) is the free response r(k) of the discrete impedance
c1 e(k-1) + c2 e(k) + c3 e(k+1) = 0 released at rest from the robot's release angle theta0
(r(-1) = r(0) = theta0; toward the reference, 0 in the deactuation). The robot is to move as r.

Plant model: an ``ArxModel`` whose input is the SIGNED COMMAND u(k) [Pa] (the setpoint held
during period k; ``meta["command_to_input_delay"] == 0``, identified by
``twin.experiments.identification.identify_command_model``)::

    y(k+1) = sum_i A_i y(k-i) + sum_j B_j u(k-j)                                    (2)

On the twin the regulator reaches a setpoint within the period, so B_0 carries the effect of the
period's own pressure and the model's zero stays inside the unit circle (-0.56); with the board's
regulator (5 ms dead time, pulses: ``pneumatics.actuation = "board"``) it does not, B_1 > B_0 and
the zero lies outside (-3.2). The feedforward then cannot invert B(z) step by step (it would grow
as the zero's modulus to the k-th power) and is PLANNED instead (below).

Control law, u(k) = u_ff(k) + u_sw(k) [Pa]:

* equivalent control (feedforward), the model inverted along the target::

      u_ff(k) = (r(k+1) - sum_i A_i r(k-i) - sum_{j>=1} B_j u_ff(k-j)) / B_0,   clipped

  with the held state before the release (y = theta0, u = the hold pressure u0). With an exact
  model, u_ff alone puts the robot on r; it uses no measurement, so it adds no loop gain: the
  loop's stability rests on the feedback below alone. The hold correction: the robot's own
  hold before the release (theta0 under u0) against the design twin's (``hold_gain_rad_per_pa``
  = theta0 / u0 there) gives kappa = (theta0 / u0) / hold_gain, how many times as compliant
  this robot is, projected on [``hold_ratio_min``, ``hold_ratio_max``]; u_ff(k) gets the
  stiffness the model misses, + (1/kappa - 1) r(k+1) / hold_gain, and the model's input
  history starts at u0 less that (so the model rests at theta0). Fixed at the reset, from a
  measurement at rest: it adds no loop gain either. When a zero of B(z) has modulus >= 0.9
  the whole sequence u_ff(0..N-1) (N = 2 s) is planned at the first step instead: the lifted
  least squares min |y_free + G u - r|^2 + rho |u|^2 on the model (G its impulse responses),
  bounded for any zero, then clipped; after the plan the command that holds the reference.
* switching control with a boundary layer (Slotine's sliding mode) on the tracking error
  e(k) = theta(k) - r(k - L) (L = ``sensor_latency_s`` / T: the target delayed by the sensor's
  age, so a late sample is compared with the target of its own time)::

      s(k) = (e(k) - e(k-n)) / (n T) + lambda e(k)      (n = ``derivative_span``)     [rad/s]
      u_sw(k) = -K sat(s(k) / Phi),     K = k_d Phi                                 [Pa]

  Inside the layer |s| <= Phi this is a PD on the error (k_p = k_d lambda, k_d); outside it
  the correction is bounded by K, so a plant far from the model gets at most K of feedback (no
  large-amplitude limit cycle from it) while u_ff still acts. A robot the hold finds kappa > 1
  times as compliant as the design's gets K / kappa (``hold_softens_feedback``): its loop gain,
  and so the margins below, stay those designed on the model (``switching_gain_pa``; the
  board's image carries it).
* deadband: |u| below max(``command_deadband_pa``, 3.5 sigma_u) gives u = 0 (every chamber
  vents; the robot's own spring holds 0), sigma_u = sigma_theta sqrt(k_p^2 + 2 k_d^2 / T^2)
  the command noise from ``sensor_noise_std_rad``: the valves rest once the target has.

Margins (``margins()``): the feedback loop's gain and phase margins on the model, the loop
L(z) = C(z) P(z) with P the ARX from u to y and C(z) = k_d (1 - z^-1) / T + k_p and the
sensor delay (L periods, rounded up), so a design outside the robust region is reported.

API: ``TrackingSmc(model, impedance, TrackingParams(...), dt=None)``; ``reset(theta0_rad,
u0_pa=0.0, theta_ref_rad=None)``; ``step(theta_rad, theta_ref_next_rad) -> float`` [Pa];
``signals()``: s [rad/s], e [rad], r [rad], u_ff, u_sw, u_cmd, u_applied [Pa].
Imports numpy (construction and margins only) and the standard library.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.arx_model import ArxModel
from controllers.base import (
    DEFAULT_P_MAX_PA,
    DEFAULT_THETA_LIMIT_RAD,
    ModelError,
    NotResetError,
    ParameterError,
    bad_pressure,
    check_angle,
    check_dt,
    check_range,
    check_same_dt,
    check_step_inputs,
    command_limits,
)
from controllers.impedance import DiscreteImpedance, ImpedanceSpec, discrete_on

# the deadband holds this many standard deviations of the command noise: at 3 the valves of one
# bluetooth draw in 25 re-opened 16 times a second at rest (0.4 deg peak to peak); a hysteresis
# instead slowed the settling on three draws in 25 (docs/control.md)
NOISE_SIGMAS = 3.5
# a model zero this close to the unit circle or beyond: the feedforward is planned over the
# horizon (lifted least squares) instead of inverted step by step
PREVIEW_ZERO_ABS = 0.9
PREVIEW_HORIZON_S = 2.0
# below this hold command the hold gain theta0 / u0 says nothing (no correction) [Pa]
HOLD_MIN_PA = 1000.0


@dataclass(frozen=True)
class TrackingParams:
    """Parameters of ``TrackingSmc`` (units beside each field)."""

    p_max_pa: float = DEFAULT_P_MAX_PA  # supply limit; command clipped to [-p_max, p_max] [Pa]
    allow_negative: bool = True  # negative commands (opposite chamber) possible [-]
    variant: str = "tracking"  # the registry's name of this law [-]
    # k_d = K / Phi and lambda of s = e' + lambda e (k_p = k_d lambda = 28 kPa/rad): phase margin
    # 61 deg with the bluetooth link's delay; k_d 3000 and lambda 16.7 left 48 deg and the loop
    # rang at ~3.5 Hz on a valve delay x1.4-1.9, missing open loop's settling (docs/control.md)
    damping_gain_pa_per_rad_s: float = 3500.0  # [Pa / (rad/s)]
    surface_lambda_per_s: float = 8.0  # [1/s]
    boundary_layer_rad_s: float = 3.0  # Phi: u_sw saturates at K = k_d Phi [rad/s]
    sensor_latency_s: float = 0.0  # age of a sample when it is read [s]
    sensor_noise_std_rad: float = 0.0  # sensor noise the deadband must contain [rad]
    command_deadband_pa: float = 800.0  # |u| below this gives u = 0 (valves rest) [Pa]
    derivative_span: int = 2  # e' from (e(k) - e(k-n)) / (n T): n = 2 halves the noise [-]
    theta_limit_rad: float = DEFAULT_THETA_LIMIT_RAD  # plausible |theta| [rad]
    require_minimum_phase: bool = False  # refuse B(z) zeros with |z| >= 1 [-] (else: preview)
    # theta0 / u0 at the hold of the twin the model was identified on (0: no hold correction):
    # the robot's own hold tells its static gain, so u_ff gets the stiffness the model misses
    hold_gain_rad_per_pa: float = 0.0  # [rad/Pa]
    hold_ratio_min: float = 0.5  # projection of kappa = (theta0 / u0) / hold_gain [-]
    hold_ratio_max: float = 2.0  # [-]
    # a robot more compliant than the design's (kappa > 1) gets u_sw / kappa: the loop gain
    # the margins were designed for (soft, lightly damped draws limit-cycled without it)
    hold_softens_feedback: bool = True  # [-]

    def __post_init__(self) -> None:
        if self.variant != "tracking":
            raise ParameterError(f"variant = {self.variant!r}; allowed: 'tracking'")
        check_range("p_max_pa", self.p_max_pa, 0.0, math.inf, "Pa", lo_open=True)
        check_range(
            "damping_gain_pa_per_rad_s", self.damping_gain_pa_per_rad_s, 0.0, 1e6, "Pa/(rad/s)"
        )
        check_range("surface_lambda_per_s", self.surface_lambda_per_s, 0.0, 1e3, "1/s")
        check_range(
            "boundary_layer_rad_s", self.boundary_layer_rad_s, 0.0, 1e3, "rad/s", lo_open=True
        )
        check_range("sensor_latency_s", self.sensor_latency_s, 0.0, 1.0, "s")
        check_range("sensor_noise_std_rad", self.sensor_noise_std_rad, 0.0, 0.5, "rad")
        check_range("command_deadband_pa", self.command_deadband_pa, 0.0, math.inf, "Pa")
        check_range("theta_limit_rad", self.theta_limit_rad, 0.0, math.pi, "rad", lo_open=True)
        check_range("hold_gain_rad_per_pa", self.hold_gain_rad_per_pa, 0.0, 1.0, "rad/Pa")
        check_range("hold_ratio_min", self.hold_ratio_min, 0.0, 1.0, "-", lo_open=True)
        check_range("hold_ratio_max", self.hold_ratio_max, 1.0, 100.0, "-")
        if self.derivative_span not in (1, 2, 3):
            raise ParameterError(f"derivative_span = {self.derivative_span!r}; allowed: 1, 2, 3")

    @property
    def kp_pa_per_rad(self) -> float:
        """k_p = k_d lambda [Pa/rad]."""
        return self.damping_gain_pa_per_rad_s * self.surface_lambda_per_s


def check_command_model(model: ArxModel, require_minimum_phase: bool = True) -> None:
    """Refuse a model ``TrackingSmc`` cannot invert (one-line ``ModelError``)."""
    if not isinstance(model, ArxModel):
        raise ModelError(f"model = {type(model).__name__}; allowed: an ArxModel")
    delay = (model.meta or {}).get("command_to_input_delay", None)
    if model.delay != 0 or delay != 0:
        raise ModelError(
            f"model delay = {model.delay}, command_to_input_delay = {delay!r}; allowed: 0 and 0"
            " (an ARX from the signed command, twin.experiments.identification."
            "identify_command_model)"
        )
    if model.y_unit != "rad" or model.u_unit != "Pa":
        raise ModelError(f"model units = {model.y_unit}, {model.u_unit}; allowed: rad, Pa")
    b0 = float(model.B[0])
    if not b0 > 0.0:
        raise ModelError(f"model.B[0] = {b0!r}; allowed: > 0 (more pressure bends further)")
    if require_minimum_phase and model.m > 1:
        zmax = float(np.max(np.abs(np.roots(model.B))))
        if zmax >= 1.0:
            raise ModelError(
                f"model.B zeros max |z| = {zmax:.6g}; allowed: < 1 (u_ff inverts B(z))"
            )


class TrackingSmc:
    """Eq. 7 target tracked by model feedforward plus a boundary-layer sliding mode."""

    takes_applied_input = False
    input_delay = 0

    def __init__(
        self,
        model: ArxModel,
        impedance: ImpedanceSpec | DiscreteImpedance,
        params: TrackingParams | None = None,
        dt: float | None = None,
    ) -> None:
        params = TrackingParams() if params is None else params
        check_command_model(model, params.require_minimum_phase)
        if dt is not None:
            check_same_dt("dt", check_dt(dt), "model.dt", float(model.dt))
        impedance = discrete_on(impedance, model.dt)
        self.model, self.impedance, self.params = model, impedance, params
        self.dt = float(model.dt)
        self._A = tuple(float(a) for a in model.A)
        self._B = tuple(float(b) for b in model.B)
        self._yoff, self._uoff = float(model.y_offset), float(model.u_offset)
        self._a1 = -impedance.c2 / impedance.c3
        self._a2 = -impedance.c1 / impedance.c3
        self._kd = float(params.damping_gain_pa_per_rad_s)
        self._lam = float(params.surface_lambda_per_s)
        self._phi = float(params.boundary_layer_rad_s)
        self._K = self._kd * self._phi
        self._Keff = self._K  # K after the hold (reset)
        self.hold_ratio = 1.0
        self._lat = float(params.sensor_latency_s) / self.dt  # [periods]
        zeros = np.roots(self._B) if len(self._B) > 1 else np.zeros(0)
        self._preview = bool(zeros.size and np.max(np.abs(zeros)) >= PREVIEW_ZERO_ABS)
        self._horizon = max(1, round(PREVIEW_HORIZON_S / self.dt))
        kp = self._kd * self._lam
        self._span = int(params.derivative_span)
        sigma_u = float(params.sensor_noise_std_rad) * math.sqrt(
            kp * kp + 2.0 * (self._kd / (self._span * self.dt)) ** 2
        )
        self.deadband_pa = max(float(params.command_deadband_pa), NOISE_SIGMAS * sigma_u)
        self._lo, self._hi = command_limits(float(params.p_max_pa), bool(params.allow_negative))
        self._lim = float(params.theta_limit_rad)
        self._ready = False
        self._sig = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def reset(
        self, theta0_rad: float, u0_pa: float = 0.0, theta_ref_rad: float | None = None
    ) -> None:
        """At rest at ``theta0_rad`` [rad] under the command ``u0_pa`` [Pa]; the target starts
        there; ``theta_ref_rad`` [rad] (None: the first step's reference) is where it goes."""
        th = check_angle("theta0_rad", theta0_rad, self._lim)
        u0 = float(u0_pa)
        if not math.isfinite(u0):
            raise bad_pressure("u0_pa", u0)
        self._theta0 = th
        self._ref = (
            None
            if theta_ref_rad is None
            else check_angle("theta_ref_rad", theta_ref_rad, self._lim)
        )
        y0 = th - self._yoff
        self.hold_ratio, self._dk = self._hold_correction(th, u0)
        soften = self.params.hold_softens_feedback and self.hold_ratio > 1.0
        self._Keff = self._K / self.hold_ratio if soften else self._K
        self._yh = [y0] * len(self._A)  # model-unit target history r(k), r(k-1), ...
        # the model's input history: the hold less the stiffness it misses (at rest there)
        u_model0 = u0 - self._uoff - self._dk * th
        self._uh = [u_model0] * max(len(self._B) - 1, 0)  # u_ff(k-1), ...
        self._r_list = [th]  # r(0), r(1), ... [rad] (for the latency-delayed target)
        self._dev = self._dev_prev = None  # r(k) - ref, r(k-1) - ref
        self._eh: list[float] = []  # e(k-1), e(k-2), ... (at most derivative_span)
        self._k = 0
        self._plan: list[float] | None = None
        self._u_rest = 0.0
        self._ready = True
        self._sig = (0.0, 0.0, th, 0.0, 0.0, u0, u0)

    def _hold_correction(self, theta0: float, u0: float) -> tuple[float, float]:
        """(kappa [-], the stiffness u_ff adds per rad of target [Pa/rad]) from the hold:
        kappa = (theta0 / u0) / hold_gain, projected on [hold_ratio_min, hold_ratio_max]; a
        robot kappa times as compliant as the design's needs 1/kappa of its static command, so
        u_ff(k) += (1/kappa - 1) r(k+1) / hold_gain. (1, 0) without a hold gain or a hold."""
        p = self.params
        g = float(p.hold_gain_rad_per_pa)
        if g <= 0.0 or abs(u0) < HOLD_MIN_PA or theta0 * u0 <= 0.0:
            return 1.0, 0.0
        kappa = min(max(theta0 / u0 / g, p.hold_ratio_min), p.hold_ratio_max)
        return kappa, (1.0 / kappa - 1.0) / g

    def _preview_plan(self) -> list[float]:
        """u_ff(0..N-1) [model units] minimising sum_k (y(k) - r(k))^2 + rho |u|^2 over the
        preview horizon on the model from the held state (a lifted least-squares inverse: it
        stays bounded for a model whose zero lies outside the unit circle, where the step-by-step
        inverse diverges); rho = 1e-6 of the mean squared impulse response times N."""
        A = np.asarray(self._A)
        B = np.asarray(self._B)
        n = self._horizon
        dev = self.impedance.free_response(self._theta0 - self._ref, n)
        r = self._ref + dev[1:] - self._yoff

        def run(u: np.ndarray, y0: float, u_hist: float) -> np.ndarray:
            y = [y0] * A.size
            uh = [u_hist] * (B.size - 1) + list(u)
            out = np.zeros(n)
            for k in range(n):
                acc = float(np.dot(A, y[::-1][: A.size]))
                acc += sum(B[j] * uh[B.size - 1 + k - j] for j in range(B.size))
                y.append(acc)
                out[k] = acc
            return out

        y_free = run(np.zeros(n), self._yh[0], self._uh[0] if self._uh else 0.0)
        impulse = run(np.r_[1.0, np.zeros(n - 1)], 0.0, 0.0)
        G = np.zeros((n, n))
        for j in range(n):
            G[j:, j] = impulse[: n - j]
        rho = 1e-6 * float(np.sum(impulse**2))
        u = np.linalg.solve(G.T @ G + rho * np.eye(n), G.T @ (r - y_free))
        # the command that holds the reference at rest once the plan has run out
        self._u_rest = (self._ref - self._yoff) * (1.0 - float(A.sum())) / float(B.sum())
        return [float(x) for x in u]

    def _target_at(self, x: float) -> float:
        """r at (fractional) sample x <= k [rad]; r(x < 0) = theta0."""
        if x <= 0.0:
            return self._r_list[0]
        i = int(x)
        f = x - i
        r = self._r_list
        return r[i] if f == 0.0 or i + 1 >= len(r) else r[i] * (1.0 - f) + r[i + 1] * f

    def step(self, theta_rad: float, theta_ref_next_rad: float) -> float:
        """Command u(k) [Pa] from theta(k) [rad] and theta_ref(k+1) [rad]."""
        if not self._ready:
            raise NotResetError("TrackingSmc.step called before reset(); allowed: reset first")
        check_step_inputs(theta_rad, theta_ref_next_rad, self._lim)
        if self._ref is None:
            self._ref = theta_ref_next_rad
        if self._dev is None:
            self._dev = self._dev_prev = self._theta0 - self._ref
        # the target one step ahead: eq. 7 recurrence of the deviation from the reference
        dev_next = self._a1 * self._dev + self._a2 * self._dev_prev
        r_next = self._ref + dev_next
        # equivalent control: the model placed on r(k+1) from the target's own history, or
        # (a model with a zero outside the unit circle) the planned preview inverse
        A, B, yh, uh = self._A, self._B, self._yh, self._uh
        if self._plan is None and self._preview:
            self._plan = self._preview_plan()
        if self._plan is not None:
            k0 = self._k
            u_ff = self._plan[k0] if k0 < len(self._plan) else self._u_rest
        else:
            acc = r_next - self._yoff
            for i, a in enumerate(A):
                acc -= a * yh[i]
            for j in range(1, len(B)):
                acc -= B[j] * uh[j - 1]
            u_ff = acc / B[0]
        u_ff = self._lo if u_ff < self._lo else self._hi if u_ff > self._hi else u_ff
        u_model = u_ff  # the model's own input history stays the model's
        if self._dk:
            u_ff += self._dk * r_next
            u_ff = self._lo if u_ff < self._lo else self._hi if u_ff > self._hi else u_ff
        # switching control on the error against the target of the sample's own time
        k = self._k
        e = theta_rad - self._target_at(k - self._lat)
        eh = self._eh
        de = (e - eh[-1]) / (len(eh) * self.dt) if eh else 0.0
        s = de + self._lam * e
        x = s / self._phi
        u_sw = -self._Keff * (1.0 if x > 1.0 else -1.0 if x < -1.0 else x)
        u_cmd = u_ff + self._uoff + u_sw
        u = self._lo if u_cmd < self._lo else self._hi if u_cmd > self._hi else u_cmd
        if -self.deadband_pa < u < self.deadband_pa:
            u = 0.0
        # advance the target and the feedforward's own history (not the measured angle)
        yh.pop()
        yh.insert(0, r_next - self._yoff)
        if uh:
            uh.pop()
            uh.insert(0, u_model)
        self._dev_prev, self._dev = self._dev, dev_next
        self._r_list.append(r_next)
        eh.insert(0, e)
        if len(eh) > self._span:
            eh.pop()
        self._k = k + 1
        self._sig = (s, e, self._r_list[k], u_ff + self._uoff, u_sw, u_cmd, u)
        return u

    @property
    def switching_gain_pa(self) -> float:
        """K of u_sw = -K sat(s / Phi) [Pa] as the last reset set it: k_d Phi, divided by the
        hold ratio kappa when the robot is softer than the design's (the board's image K)."""
        return self._Keff

    def signals(self) -> dict[str, float]:
        """s [rad/s], e [rad], r (the target at this sample) [rad], u_ff, u_sw, u_cmd (before
        clipping), u_applied [Pa] of the last step."""
        s, e, r, u_ff, u_sw, u_cmd, u = self._sig
        return {
            "s": float(s),
            "e": float(e),
            "r": float(r),
            "u_ff": float(u_ff),
            "u_sw": float(u_sw),
            "u_cmd": float(u_cmd),
            "u_applied": float(u),
        }

    def margins(self, n_freq: int = 4000) -> dict[str, float]:
        """Gain margin [-] and phase margin [deg] of the feedback loop on the model, with the
        sensor delay rounded up to whole periods (inside the boundary layer, where u_sw is the
        PD k_p + k_d (1 - z^-n) / (n T); outside it the feedback is bounded by K)."""
        T = self.dt
        w = np.linspace(1e-3, math.pi, int(n_freq))  # rad/sample
        z = np.exp(1j * w)
        a = np.asarray(self._A)
        b = np.asarray(self._B)
        den = 1.0 - sum(a[i] * z ** (-(i + 1)) for i in range(a.size))
        num = sum(b[j] * z ** (-(j + 1)) for j in range(b.size))
        delay = math.ceil(self._lat - 1e-9)
        n = self._span
        c = self._kd * (1.0 - z ** (-n)) / (n * T) + self._kd * self._lam
        loop = c * num / den * z ** (-delay)
        mag, ph = np.abs(loop), np.unwrap(np.angle(loop))
        out = {"gain_margin": math.inf, "phase_margin_deg": math.inf, "delay_periods": delay}
        cross = np.flatnonzero(np.diff(np.sign(np.sin(ph))) != 0)
        gm = [1.0 / mag[i] for i in cross if np.cos(ph[i]) < 0]
        if gm:
            out["gain_margin"] = float(min(gm))
        unit = np.flatnonzero(np.diff(np.sign(mag - 1.0)) != 0)
        if unit.size:
            pm = [180.0 + math.degrees(math.remainder(ph[i], 2 * math.pi)) for i in unit]
            out["phase_margin_deg"] = float(min(pm))
        return out
