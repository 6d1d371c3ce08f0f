"""Discrete sliding-mode impedance controller (Khan and Li 2024, eqs. 3, 8, 11-13, 15).

Plant model (an ``ArxModel`` of any orders n, m with delay 0), in the model's deviation
variables y = theta - y_offset, v = u - u_offset and in the model's units (rad or deg, Pa or kPa;
this controller converts at its boundary, everything outside is SI)::

    y(k+1) = sum_{i<n} A_i y(k-i) + sum_{j<m} B_j v(k-j) + d(k)                    (2)

Disturbance estimate, one step delayed, built from the APPLIED (clipped, or reported by the
plant) inputs::

    d_hat(k) = d(k-1) = y(k) - sum_i A_i y(k-1-i) - sum_j B_j v(k-1-j)              (3)

Sliding function on the error e = theta - theta_ref (eq. 8 with f = c e folded into k_bar, so
c4 f = 0; c1..c3 from ``DiscreteImpedance``)::

    s(k) = c1 e(k-1) + c2 e(k) + c3 e(k+1)

Control law (11)-(13) with the saturation (15) in place of sign()::

    v(k) = -B_0^{-1} {sum_i A_i y(k-i) + sum_{j>=1} B_j v(k-j) + d_hat(k) - y_ref(k+1)}
           -(c3 B_0)^{-1} {c1 e(k-1) + c2 e(k)}                                     (u_eq)
           -G (c3 B_0)^{-1} sat(s(k-1) / delta)                                     (u_sw)

s(k-1) = c1 e(k-2) + c2 e(k-1) + c3 e(k) is the newest sliding value computable at step k. At
the first step after ``reset`` s(-1) is taken as 0: the rest state before release holds the
spring term and is not on the surface, so it must not fire the switching term.

Choice of G and delta (automatic, no hand tuning). Substituting the law into (2) gives, while
the command is not clipped, the closed loop (14) with (15)::

    s(k) = c3 d_tilde(k) - G sat(s(k-1) / delta),   d_tilde(k) = d(k) - d(k-1)

d_tilde is the difference of two one-step residuals, each bounded by r = model.residual_bound
(else 3 model.noise_std), so |d_tilde| <= D = 2 r; D can also be given directly
(``disturbance_step_bound_rad``, e.g. rho Ts of the paper's eq. 5). With the band W = c3 D and a
gain ratio a = G / delta in [0, 1) (``gain_ratio``; the variant's default: 0.3 robust, 0.8 paper)
we take::

    delta = W / (1 - a),   G = a delta = a W / (1 - a)         (a = 0.5: delta = 2 W, G = W)

Bound: |s(k)| <= delta for every k >= 1 (every step after the first), whatever s(k-1):
if |s(k-1)| <= delta then |s(k)| <= a |s(k-1)| + W <= a delta + W = delta; otherwise
|s(k)| <= G + W = delta. So the boundary layer contains the disturbance band, is reached in one
step and is invariant. Inside it s obeys s(k) = -a s(k-1) + c3 d_tilde(k) (pole -a, stable iff
G < delta), so |s(k)| <= a^j |s(k-j)| + W (1 - a^j) / (1 - a). The bound is attained by a
d_tilde alternating in sign each step; for a slowly varying d_tilde, s -> c3 d_tilde / (1 + a),
a factor 1 / (1 + a) below G = 0, where s(k) = c3 d_tilde(k) exactly. If G > delta (a > 1) the
layer is unstable and s chatters: it alternates in sign with |s| in [G - W, G + W]. For any
G, delta: |s(k)| <= G + W for k >= 1 (``s_bound``; = delta with the rule). In terms of
the error: e(k+1) = -(c1 e(k-1) + c2 e(k)) / c3 + s(k) / c3, the target impedance (7) driven by
an input of at most delta / c3 = D / (1 - a) [rad]. The switching input is at most
G / (c3 |B_0|) = a D / ((1 - a) |B_0|). Clipping adds c3 B_0 (v_applied - v_computed) to s(k),
so the bound holds only while the command is inside [-p_max, p_max].

Input delay (``SmcParams.input_delay`` = D, default from ``model.meta["command_to_input_delay"]``,
else 0 as in the paper). When the model's input is a quantity the command only sets D periods
later (a chamber pressure measured at each sample, which the setpoint sent now reaches by the
next sample: D = 1), the law above would invert a pressure that is already fixed. The controller
then predicts y(k+1), ..., y(k+D) with the model (d_hat held; the inputs up to v(k+D-1) are known:
commanded earlier, or reported through ``u_applied_prev``, which then means the newest realised
input v(k-1+D)) and places y(k+D+1) on the surface s(k+D) = 0: eq. (11) shifted by D steps, with
the reference held at theta_ref(k+1). Inside the layer s(k+D) = -a s(k-1) + (prediction errors),
poles of modulus a^(1/(D+1)): stable for a < 1, but closer to the unit circle as D grows.

Variants (``SmcParams.variant``): ``"paper"``, the law above exactly; ``"robust"`` (default),
eqs. 3 and 11 with a reference model, a small adaptive switching gain, d_hat as a two-sample
mean through a low-pass and a command deadband (each an option of ``controllers.smc_params``).
Why each step, and what it measured on the twin: docs/control.md, "The SMC's design notes".

Refused models (``ModelError``): delay > 0; B_0 = 0 or |B_0| <= 3 B_std[0] when B_std is known;
zeros of B(z) on or outside the unit circle (u_eq inverts B, so the input would diverge) unless
``require_minimum_phase=False``; units other than rad/deg and Pa/kPa; no residual bound, noise
std or ``disturbance_step_bound_rad``; a ``dt`` or impedance ``dt`` differing from model.dt.

API: ``SmcController(model, impedance, params=SmcParams(), dt=None)``; ``reset(theta0_rad,
u0_pa=0.0, theta_ref_rad=None)``; ``step(theta_rad, theta_ref_next_rad, u_applied_prev=None)
-> float`` [Pa] (``u_applied_prev``: the input [Pa] the plant really applied during the last
period, replacing the controller's own clipped command in the regressors); ``signals()``: s,
d_hat [SI: rad-based], u_eq, u_sw, u_cmd, u_applied [Pa], e [rad]. Hot path in plain floats.
Imports numpy (construction only) and the standard library.
"""

from __future__ import annotations

import math
from operator import mul

import numpy as np

from controllers.arx_model import ArxModel
from controllers.base import (
    U_UNITS,
    Y_UNITS,
    ModelError,
    NotResetError,
    bad_pressure,
    check_angle,
    check_dt,
    check_range,
    check_same_dt,
    check_step_inputs,
    command_limits,
)
from controllers.impedance import DiscreteImpedance, ImpedanceSpec, discrete_on
from controllers.smc_params import VARIANTS, SmcParams  # noqa: F401 (re-exported)


def _check_model(model: ArxModel, require_minimum_phase: bool) -> None:
    if not isinstance(model, ArxModel):
        raise ModelError(f"model = {type(model).__name__}; allowed: an ArxModel")
    if model.delay != 0:
        raise ModelError(
            f"model.delay = {model.delay} samples; allowed: 0 (MATLAB nk = 1) - identify"
            " without extra input delay"
        )
    if model.y_unit not in Y_UNITS:
        raise ModelError(f"model.y_unit = {model.y_unit!r}; allowed: {sorted(Y_UNITS)}")
    if model.u_unit not in U_UNITS:
        raise ModelError(f"model.u_unit = {model.u_unit!r}; allowed: {sorted(U_UNITS)}")
    for name in ("y_offset", "u_offset"):
        if not math.isfinite(getattr(model, name)):
            raise ModelError(f"model.{name} = {getattr(model, name)!r}; allowed: finite")
    b0 = float(model.B[0])
    scale = float(np.max(np.abs(model.B)))
    if b0 == 0.0 or abs(b0) <= 1e-12 * scale:
        raise ModelError(f"model.B[0] = {b0!r}; allowed: non-zero (u_eq divides by B_0)")
    if model.B_std is not None and model.B_std.size >= 1 and math.isfinite(model.B_std[0]):
        if abs(b0) <= 3.0 * float(model.B_std[0]):
            raise ModelError(
                f"model.B[0] = {b0!r} with B_std[0] = {float(model.B_std[0])!r}; allowed:"
                " |B[0]| > 3 B_std[0] (B_0 not significantly non-zero)"
            )
    if require_minimum_phase and model.m > 1:
        zmax = float(np.max(np.abs(np.roots(model.B))))
        if zmax >= 1.0:
            raise ModelError(
                f"model.B zeros max |z| = {zmax:.6g}; allowed: < 1 (u_eq inverts B(z); set"
                " SmcParams.require_minimum_phase=False to accept a diverging input)"
            )


class SmcController:
    """Discrete sliding-mode impedance controller for an ArxModel (see the module docstring)."""

    takes_applied_input = True  # step(..., u_applied_prev=v) corrects the input history

    def __init__(
        self,
        model: ArxModel,
        impedance: ImpedanceSpec | DiscreteImpedance,
        params: SmcParams | None = None,
        dt: float | None = None,
    ) -> None:
        params = SmcParams() if params is None else params
        _check_model(model, params.require_minimum_phase)
        if dt is not None:
            check_same_dt("dt", check_dt(dt), "model.dt", float(model.dt))
        impedance = discrete_on(impedance, model.dt)
        self.model = model
        self.impedance = impedance
        self.params = params
        self.dt = float(model.dt)

        ys = Y_UNITS[model.y_unit]  # model y unit per rad
        us = U_UNITS[model.u_unit]  # model u unit per Pa
        self._ys, self._us = ys, us
        self._yoff, self._uoff = float(model.y_offset), float(model.u_offset)
        self._A = tuple(float(a) for a in model.A)
        self._A0 = (0.0, *self._A)  # shifted: pairs A_i with y(k-1-i)
        self._B = tuple(float(b) for b in model.B)
        self._Bt = self._B[1:]  # B_1..B_{m-1}, paired with v(k-1)..
        self._c1, self._c2, self._c3 = impedance.c1, impedance.c2, impedance.c3
        b0 = self._B[0]
        self._inv_b0 = 1.0 / b0
        self._inv_c3b0 = 1.0 / (self._c3 * b0)

        # disturbance-step bound D [model y unit], band W, delta, G [model units of s]
        if params.disturbance_step_bound_rad is not None:
            d_bound = params.disturbance_step_bound_rad * ys
            self.bound_source = "SmcParams.disturbance_step_bound_rad"
        elif model.residual_bound is not None:
            d_bound = 2.0 * check_range("model.residual_bound", model.residual_bound, 0.0)
            self.bound_source = "2 * model.residual_bound"
        elif model.noise_std is not None:
            d_bound = 6.0 * check_range("model.noise_std", model.noise_std, 0.0)
            self.bound_source = "2 * 3 * model.noise_std"
        else:
            raise ModelError(
                "model.residual_bound = None and model.noise_std = None; allowed: one of them"
                " set, or SmcParams.disturbance_step_bound_rad given"
            )
        a = params.gain_ratio
        band = self._c3 * d_bound
        delta = band / (1.0 - a) if params.boundary_width is None else params.boundary_width * ys
        c_norm = math.sqrt(self._c1**2 + self._c2**2 + self._c3**2)
        noise_s = 3.0 * float(params.sensor_noise_std_rad) * ys * c_norm  # 3 sigma of s(k-1)
        if params.boundary_width is None and noise_s > delta:
            delta = noise_s
        G = a * delta if params.switching_gain is None else params.switching_gain * ys
        self._delta, self._G = delta, G
        self._inv_delta = 1.0 / delta if delta > 0.0 else 0.0
        self._g_c3b0 = G * self._inv_c3b0
        # SI views (s in rad-based units; d in rad)
        self.disturbance_step_bound_rad = d_bound / ys
        self.disturbance_band = band / ys  # W = c3 D
        self.boundary_width = delta / ys  # delta
        self.switching_gain = G / ys  # G
        self.s_bound = (G + band) / ys  # |s(k)| <= G + W for k >= 1 (= delta with the rule)
        self.u_sw_max_pa = abs(self._g_c3b0) / us
        self._lo, self._hi = command_limits(float(params.p_max_pa), bool(params.allow_negative))
        self._lim = float(params.theta_limit_rad)
        if params.input_delay is None:
            delay = model.meta.get("command_to_input_delay", 0) if model.meta else 0
        else:
            delay = params.input_delay
        self.input_delay = int(delay)
        tau = float(params.dhat_filter_s)
        self._lam = self.dt / (tau + self.dt)  # first-order low-pass weight of d_hat [-]
        self._avg2 = bool(params.dhat_nyquist_zero)
        self._savg = bool(params.switching_average)
        self._gdecay = float(params.gain_decay)
        self._refmodel = bool(params.reference_model)
        self._a1, self._a2 = -self._c2 / self._c3, -self._c1 / self._c3  # eq. 7 recurrence
        q = float(params.tracking_pole)
        # deviation from the reference model: e(k+1) = 2 q e(k) - q^2 e(k-1)
        self._k1, self._k2 = q * q, -2.0 * q
        self._db = float(params.command_deadband_pa)
        self._ready = False
        self._sig = (0.0, 0.0, -self._uoff, 0.0, 0.0, 0.0, 0.0)

    # ------------------------------------------------------------------------------------------
    def reset(
        self, theta0_rad: float, u0_pa: float = 0.0, theta_ref_rad: float | None = None
    ) -> None:
        """Plant at rest at ``theta0_rad`` [rad] under ``u0_pa`` [Pa]: fill every history.

        ``theta_ref_rad`` [rad]: the reference at and before the first step; None takes the
        first step's ``theta_ref_next_rad``.
        """
        th = check_angle("theta0_rad", theta0_rad, self._lim)
        u0 = float(u0_pa)
        if not math.isfinite(u0):
            raise bad_pressure("u0_pa", u0)
        y0 = th * self._ys - self._yoff
        v0 = u0 * self._us - self._uoff
        self._y0 = y0
        self._yh = [y0] * (len(self._A) + 1)  # y(k), y(k-1), ..., y(k-n) after the shift
        # v(k+D-1), ..., v(k), v(k-1), ..., v(k-m): D inputs already commanded, then the past
        self._vh = [v0] * (len(self._B) + self.input_delay)
        self._ref_pending = theta_ref_rad is None
        if theta_ref_rad is None:
            self._yr = 0.0
        else:
            self._yr = (
                check_angle("theta_ref_rad", theta_ref_rad, self._lim) * self._ys - self._yoff
            )
        self._e1 = self._e2 = y0 - self._yr
        self._first = True
        self._ready = True
        self._sig = (0.0, 0.0, v0, 0.0, u0, u0, y0 - self._yr)
        self._dprev = self._df = None  # previous raw d_hat, filtered d_hat (set at step 1)
        self._s_prev = 0.0  # s(k-2)
        self._gfac = 1.0  # adaptive factor on G (gain_decay per crossing of the surface)
        self._r = self._r_prev = None  # reference-model deviation r(k), r(k-1)

    def step(
        self, theta_rad: float, theta_ref_next_rad: float, u_applied_prev: float | None = None
    ) -> float:
        """Command u(k) [Pa] from theta(k) [rad] and theta_ref(k+1) [rad] (eqs. 3, 11-13, 15)."""
        if not self._ready:
            raise NotResetError("SmcController.step called before reset(); allowed: reset first")
        check_step_inputs(theta_rad, theta_ref_next_rad, self._lim)
        ys, us, yoff, uoff = self._ys, self._us, self._yoff, self._uoff
        yh, vh = self._yh, self._vh
        delay = self.input_delay
        if u_applied_prev is not None:
            if not -math.inf < u_applied_prev < math.inf:
                raise bad_pressure("u_applied_prev", u_applied_prev)
            vh[0] = u_applied_prev * us - uoff  # the newest realised input, v(k-1+delay)
        y = theta_rad * ys - yoff
        yh.pop()
        yh.insert(0, y)
        past = vh[delay:] if delay else vh  # v(k-1), ..., v(k-m)
        d_raw = y - sum(map(mul, self._A0, yh)) - sum(map(mul, self._B, past))  # (3)
        if self._df is None:
            self._dprev = self._df = d_raw
        d_hat = 0.5 * (d_raw + self._dprev) if self._avg2 else d_raw
        self._dprev = d_raw
        if self._lam < 1.0:
            d_hat = self._df = self._df + self._lam * (d_hat - self._df)
        yr_next = theta_ref_next_rad * ys - yoff
        if self._ref_pending:  # reference before the first step = the first one given
            self._ref_pending = False
            self._yr = yr_next
            self._e1 = self._e2 = self._y0 - yr_next
        if self._refmodel:
            if self._r is None:  # the reference model starts at rest at the release angle
                self._r = self._r_prev = self._y0 - self._yr
                self._yr = self._y0
                self._e1 = self._e2 = 0.0
            # eq. 7 free response r(k+1..k+1+delay) of the deviation: the trajectory to track
            rs, r, r_prev = [], self._r, self._r_prev
            for _ in range(delay + 1):
                r, r_prev = self._a1 * r + self._a2 * r_prev, r
                rs.append(yr_next + r)
            yr_t = rs[-1]  # target at k+1+delay
            yr_d = rs[-2] if delay >= 1 else None  # at k+delay
            yr_d1 = rs[-3] if delay >= 2 else None  # at k+delay-1
            self._r_prev, self._r = self._r, self._a1 * self._r + self._a2 * self._r_prev
            yr_next = rs[0]
        else:
            yr_t = yr_d = yr_d1 = yr_next
        e = y - self._yr
        e1 = self._e1
        c1, c2, c3 = self._c1, self._c2, self._c3
        if self._first:
            self._first = False
            s = 0.0
        else:
            s = c1 * self._e2 + c2 * e1 + c3 * e  # s(k-1)
        if delay:
            # the command sets v(k+delay): predict y(k+1..k+delay) from the model with d_hat
            # held, then place y(k+delay+1) on the surface s(k+delay) = 0 (eq. 11 shifted)
            yp = yh[:-1]
            for i in range(1, delay + 1):
                ahead = sum(map(mul, self._A, yp)) + sum(map(mul, self._B, vh[delay - i :]))
                yp.insert(0, ahead + d_hat)
                yp.pop()
            e_d = yp[0] - yr_d
            e_d1 = (yp[1] - yr_d1) if delay > 1 else e
            v_eq = -(
                sum(map(mul, self._A, yp)) + sum(map(mul, self._Bt, vh)) + d_hat - yr_t
            ) * self._inv_b0 - (
                (self._k1 * e_d1 + self._k2 * e_d) * self._inv_b0
                if self._refmodel
                else (c1 * e_d1 + c2 * e_d) * self._inv_c3b0
            )
        else:
            v_eq = -(
                sum(map(mul, self._A, yh)) + sum(map(mul, self._Bt, vh)) + d_hat - yr_next
            ) * self._inv_b0 - (
                (self._k1 * e1 + self._k2 * e) * self._inv_b0
                if self._refmodel
                else (c1 * e1 + c2 * e) * self._inv_c3b0
            )  # (11)
        if s * self._s_prev < 0.0:  # the surface was crossed: the reaching phase is over
            self._gfac *= self._gdecay
        s_sw = 0.5 * (s + self._s_prev) if self._savg else s
        self._s_prev = s
        if self._inv_delta:
            r = s_sw * self._inv_delta
            sat = 1.0 if r > 1.0 else -1.0 if r < -1.0 else r  # (15)
        else:
            sat = 1.0 if s_sw > 0.0 else -1.0 if s_sw < 0.0 else 0.0
        v_sw = -self._g_c3b0 * self._gfac * sat  # (12)
        u_cmd = (v_eq + v_sw + uoff) / us  # (13) [Pa]
        u = self._lo if u_cmd < self._lo else self._hi if u_cmd > self._hi else u_cmd
        if -self._db < u < self._db:
            u = 0.0  # small commands vent both chambers: the valves rest
        vh.pop()
        vh.insert(0, u * us - uoff)  # the APPLIED input enters the regressors
        self._e2 = e1
        self._e1 = e
        self._yr = yr_next
        self._sig = (s, d_hat, v_eq, v_sw, u_cmd, u, e)
        return u

    def signals(self) -> dict[str, float]:
        """Internals of the last step in SI: s = s(k-1) [units of c3 x rad], d_hat [rad],
        u_eq, u_sw, u_cmd (before clipping), u_applied [Pa], e = theta(k) - theta_ref(k) [rad]."""
        s, d_hat, v_eq, v_sw, u_cmd, u, e = self._sig
        ys, us = self._ys, self._us
        return {
            "s": float(s / ys),
            "d_hat": float(d_hat / ys),
            "u_eq": float((v_eq + self._uoff) / us),
            "u_sw": float(v_sw / us),
            "u_cmd": float(u_cmd),
            "u_applied": float(u),
            "e": float(e / ys),
        }
