"""Pump, 3/3 valves and chamber gas, advanced once per physics step (the pure-Python reference).

Per chamber the state is the gas mass m [kg] in a volume V [m^3] that follows the body,
V_i = A_i (L + l_i - l0_i) + V_dead with l_i the chamber tendon length and l0_i its length at
the straight reference pose. The gas obeys the polytropic relation referenced to atmosphere at
the supply temperature T0,

    p = p_atm (m / (rho_atm V))^n,   rho_atm = p_atm / (R T0),

so a sealed chamber keeps m and follows p V^n = const exactly, whatever the body does: pressures
leave [atmosphere, supply] when the volume says so (equivalently m = p V / (R T) with the
polytropic temperature T = T0 (p / p_atm)^((n-1)/n)). The mass flow through an open valve is
ISO 6358, q = C rho0 p_up sqrt(T_ref / T_up) phi(r), r = p_down / p_up, phi = 1 for r <= b
(choked), sqrt(1 - ((r - b) / (1 - b))^2) above, with a linear laminar branch for r > 0.999
(ISO 6358-3) so the flow has a finite slope at r -> 1; it runs either way through the valve
(a chamber compressed above the supply flows back into it). The flow is integrated on the mass
with the linearised trapezoidal rule (second order, A-stable; with the flow's
analytic slope); a step never carries the chamber past the pressure on the other side of the
valve, where the flow is zero, which keeps it monotone when the laminar time constant near equal
pressures is shorter than the step. Nothing is clamped.

Valves switch ``valve_delay_s`` after they are commanded, at any instant (a switch that lands
within a step splits that step's flow). In pressure mode an inner regulator picks the valve
state from the setpoint every physics step: it predicts the pressure at the moment a switch sent
now would land (integrating the flow through the switches still in flight, as the chamber itself
is integrated, volume held) and closes a flowing valve exactly when that prediction crosses the
setpoint, so neither the delay nor a pulse shorter than a step makes it overshoot; a closed valve
reopens when the pressure leaves +- ``regulator_band_pa``. A setpoint within the band of
atmosphere vents the chamber.

Timing within a physics step t_k -> t_k + h (see ``Pneumatics.gas_step``): the step starts from
the volume at t_k (the body's state at t_k, not one step older), the volume is extrapolated
linearly over the step and each flow piece sees it at its midpoint, and the force handed to the
body is the pressure at t_k (the leapfrog kick), so the coupled response is second order in h.

``twin/physics/_gas.c`` is the same algorithm in C, operation for operation (the compiled path
runs a whole control period, mj_step included); this module is its reference and fallback.
"""

from __future__ import annotations

import math

from twin.physics.config import PneumaticsConfig
from twin.plant import N_CHAMBERS, ValveState

R_AIR = 287.05  # specific gas constant of air [J/(kg K)]
RHO0 = 1.185  # ISO 6358 reference density [kg/m^3] at 100 kPa, 293.15 K
T_REF = 293.15  # ISO 6358 reference temperature [K]
LAMINAR_RATIO = 0.999
# the regulator's prediction integrates in steps of at least this [s] (second-order steps, well
# below the ~10 ms fill time), so that what it predicts does not depend on the physics step
PREDICTION_STEP_S = 0.0025
PENDING_CAPACITY = 64  # switches in flight per chamber (the C state has fixed arrays)

_INFLATE, _HOLD, _EXHAUST = int(ValveState.INFLATE), int(ValveState.HOLD), int(ValveState.EXHAUST)


def iso6358_mass_flow(
    p_up: float, p_down: float, conductance: float, b: float, t_up: float = T_REF
) -> float:
    """Mass flow [kg/s] from p_up to p_down [Pa absolute] through conductance C [m^3/(s Pa)]."""
    if p_up <= p_down:
        return 0.0
    r = p_down / p_up
    q_choked = conductance * RHO0 * p_up * math.sqrt(T_REF / t_up)
    if r <= b:
        return q_choked
    if r <= LAMINAR_RATIO:
        x = (r - b) / (1.0 - b)
        return q_choked * math.sqrt(1.0 - x * x)
    x = (LAMINAR_RATIO - b) / (1.0 - b)
    return q_choked * math.sqrt(1.0 - x * x) * (1.0 - r) / (1.0 - LAMINAR_RATIO)


class Gas:
    """The constants of the gas model (SI), shared by every chamber."""

    def __init__(self, cfg: PneumaticsConfig) -> None:
        self.p_atm = cfg.atmosphere_pa
        self.p_sup = cfg.atmosphere_pa + cfg.supply_pressure_pa
        self.c_in = cfg.inflate_conductance_m3_s_pa
        self.c_out = cfg.exhaust_conductance_m3_s_pa
        self.b = cfg.critical_pressure_ratio
        self.t0 = cfg.gas_temperature_k
        self.n = cfg.polytropic_index
        self.rho_atm = self.p_atm / (R_AIR * self.t0)
        # density at the supply pressure on the same polytrope [kg/m^3]
        self.rho_sup = self.rho_atm * (self.p_sup / self.p_atm) ** (1.0 / self.n)
        self.band = cfg.regulator_band_pa
        self.delay = cfg.valve_delay_s
        self.c_wall = cfg.wall_compliance_m3_pa

    def pressure(self, m: float, vol: float) -> float:
        """Absolute pressure [Pa] of gas mass m [kg] in the chamber of geometric volume vol
        [m^3] (with wall compliance C the gas volume is vol + C (p - p_atm): Newton, 5 steps
        from the rigid-wall pressure, on ln p - n ln(m / (rho_atm V(p))))."""
        p = self.p_atm * (m / (self.rho_atm * vol)) ** self.n
        c = self.c_wall
        if c == 0.0:
            return p
        n, p_atm, rho = self.n, self.p_atm, self.rho_atm
        for _ in range(5):
            v = vol + c * (p - p_atm)
            f = math.log(p / p_atm) - n * math.log(m / (rho * v))
            p = p - f / (1.0 / p + n * c / v)
        return p

    def mass(self, p: float, vol: float) -> float:
        """Gas mass [kg] at absolute pressure p [Pa] in geometric volume vol [m^3]."""
        return (
            self.rho_atm
            * (vol + self.c_wall * (p - self.p_atm))
            * (p / self.p_atm) ** (1.0 / self.n)
        )

    def stiffening(self, p: float, vol: float) -> float:
        """(dp/dm with compliance) / (dp/dm rigid) = 1 / (1 + n p C / V) (exactly 1 for C = 0)."""
        c = self.c_wall
        return 1.0 / (1.0 + self.n * p * c / (vol + c * (p - self.p_atm)))

    def inflow(self, state: int, p: float) -> float:
        """Mass flow into the chamber [kg/s] with its valve in ``state`` at p [Pa abs]."""
        if state == _INFLATE:
            up, c = self.p_sup, self.c_in
        elif state == _EXHAUST:
            up, c = self.p_atm, self.c_out
        else:
            return 0.0
        if p < up:
            return iso6358_mass_flow(up, p, c, self.b, self.t0)
        if p > up:
            t_ch = self.t0 * (p / self.p_atm) ** ((self.n - 1.0) / self.n)
            return -iso6358_mass_flow(p, up, c, self.b, t_ch)
        return 0.0

    def slope(self, state: int, p: float, q: float) -> float:
        """dq/dp [kg/(s Pa)] of the inflow ``q`` at p [Pa abs]: analytic where the chamber is
        downstream, a forward difference for the rarer back flow."""
        if state == _INFLATE:
            up, c = self.p_sup, self.c_in
        else:
            up, c = self.p_atm, self.c_out
        if p > up:
            dp = 1e-7 * p
            return (self.inflow(state, p + dp) - q) / dp
        b = self.b
        r = p / up
        if r <= b:
            return 0.0
        k = c * RHO0 * math.sqrt(T_REF / self.t0)
        if r <= LAMINAR_RATIO:
            x = (r - b) / (1.0 - b)
            return -k * x / ((1.0 - b) * math.sqrt(1.0 - x * x))
        x = (LAMINAR_RATIO - b) / (1.0 - b)
        return -k * math.sqrt(1.0 - x * x) / (1.0 - LAMINAR_RATIO)

    def flow_step(self, state: int, m: float, vol: float, dt: float) -> float:
        """Mass [kg] after ``dt`` [s] of flow through ``state``, limited at the far side."""
        if state == _HOLD or dt <= 0.0:
            return m
        p = self.pressure(m, vol)
        q = self.inflow(state, p)
        if q == 0.0:
            return m
        if state == _INFLATE:
            m_lim = self.rho_sup * (vol + self.c_wall * (self.p_sup - self.p_atm))
        else:
            m_lim = self.rho_atm * (vol + self.c_wall * 0.0)
        # linearised trapezoidal rule (second order, A-stable): the laminar branch near equal
        # pressures is stiff; a step that would cross the far side ends there.
        # dq/dm = dq/dp * dp/dm with dp/dm = n p / m on the polytrope
        jac = self.slope(state, p, q) * self.n * p / m * self.stiffening(p, vol)
        if jac > 0.0:
            jac = 0.0
        m_new = m + dt * q / (1.0 - 0.5 * dt * jac)
        if (q > 0.0 and m_new > m_lim) or (q < 0.0 and m_new < m_lim):
            m_new = m_lim
        return m_new

    def rate(self, state: int, p: float, m: float, vol: float) -> float:
        """dp/dt [Pa/s] from the flow alone (volume held) at p [Pa abs], mass m [kg]."""
        return self.n * p * self.inflow(state, p) / m * self.stiffening(p, vol)


def predict(
    gas: Gas, m: float, vol: float, state: int, pend: list, ts: float, t_end: float, h: float
) -> float:
    """Mass [kg] at ``t_end`` from ``m`` at ``ts`` through the switches in ``pend``, in steps
    of at most ``max(h, PREDICTION_STEP_S)`` of the chamber's own rule (volume held)."""
    t_seg, s_seg = ts, state
    for t_next, s_next in (*pend, (t_end, 0)):
        t_flow = t_next - t_seg
        if t_flow > 1e-12 and s_seg != _HOLD:
            pieces = max(1, math.ceil(t_flow / max(h, PREDICTION_STEP_S) - 1e-9))
            dtp = t_flow / pieces
            for _ in range(pieces):
                m = gas.flow_step(s_seg, m, vol, dtp)
        t_seg, s_seg = t_next, s_next
    return m


def regulate(
    gas: Gas,
    sp: float,
    p: float,
    p_prev: float,
    m: float,
    vol: float,
    state: int,
    requested: int,
    pend: list,
    ts: float,
    h: float,
) -> tuple[int, float]:
    """The regulator's request at ``ts`` [s] for setpoint ``sp`` [Pa abs], ``p_prev`` the
    pressure one step earlier [Pa abs]: (state, tau) to
    switch ``state`` one valve delay plus tau [s] from now, or (0, 0.0) for none. May queue an
    extra switch in ``pend`` for a pulse shorter than a step."""
    band, delay = gas.band, gas.delay
    if requested == _HOLD and (state == _HOLD or pend):
        # sealed, or closing: reopen only once closed and outside the band, so that a
        # prediction error cannot chain pulses while it closes
        if pend or sp - band <= p <= sp + band:
            return 0, 0.0
        want = _INFLATE if p < sp else _EXHAUST
        # the band was left within the last step: reopen from that instant (linear in time)
        edge = sp - band if want == _INFLATE else sp + band
        back = h * (p - edge) / (p - p_prev) if (p_prev - edge) * (p - edge) < 0.0 else 0.0
        rate = gas.rate(want, p, m, vol)
        if rate != 0.0 and (sp - p) / rate < h:
            pend.append((ts + delay - back, want))
            return _HOLD, (sp - p) / rate - back
        return want, -back
    m_pred = predict(gas, m, vol, state, pend, ts, ts + delay, h)
    p_pred = gas.pressure(m_pred, vol)
    rate = gas.rate(requested, p_pred, m_pred, vol)
    if requested == _INFLATE:
        if p_pred + rate * h < sp:
            return 0, 0.0
        if p_pred > sp + band:
            return _EXHAUST, 0.0
        return _HOLD, (sp - p_pred) / rate if p_pred < sp else 0.0
    if requested == _EXHAUST:
        if p_pred + rate * h > sp:
            return 0, 0.0
        if p_pred < sp - band:
            return _INFLATE, 0.0
        return _HOLD, (sp - p_pred) / rate if p_pred > sp else 0.0
    if p_pred < sp - band:
        return _INFLATE, 0.0
    if p_pred > sp + band:
        return _EXHAUST, 0.0
    return 0, 0.0


class Pneumatics:
    """Six chambers with their valves; ``step`` once per physics step (pure Python)."""

    def __init__(
        self,
        cfg: PneumaticsConfig,
        areas_m2: list[float],
        length_m: float,
        mean_force: bool = False,
    ) -> None:
        if len(areas_m2) != N_CHAMBERS:
            raise ValueError(f"{len(areas_m2)} chamber areas; allowed: {N_CHAMBERS}")
        self.cfg = cfg
        self.mean_force = bool(mean_force)  # see gas_step
        self.gas = Gas(cfg)
        self.areas = [float(a) for a in areas_m2]
        self.length = float(length_m)
        self.ten0 = [0.0] * N_CHAMBERS
        self.p_atm = self.gas.p_atm
        self.p_sup = self.gas.p_sup
        self.p_abs = [self.p_atm] * N_CHAMBERS
        self.p_prev = [self.p_atm] * N_CHAMBERS  # one step earlier
        self.mass = [0.0] * N_CHAMBERS
        self.volume = [0.0] * N_CHAMBERS
        self.volume_prev = [0.0] * N_CHAMBERS  # one step earlier
        self.valve_mass = [0.0] * N_CHAMBERS  # gas let in through the valves since reset [kg]
        self.valve = [_EXHAUST] * N_CHAMBERS  # applied
        # switch commands still travelling through the valve delay, oldest first
        self._pending: list[list[tuple[float, int]]] = [[] for _ in range(N_CHAMBERS)]
        self.setpoint_abs: list[float | None] = [None] * N_CHAMBERS  # pressure mode when set
        self._requested = [_EXHAUST] * N_CHAMBERS  # what the regulator or the user last asked
        self.k = 0  # physics steps since reset
        self.h = 0.0  # physics step [s]

    # ---- state --------------------------------------------------------------------------
    def volumes_from_lengths(self, lengths_m) -> list[float]:
        """Chamber volumes [m^3] from the chamber tendon lengths [m]."""
        dead, L = self.cfg.dead_volume_m3, self.length
        return [
            self.areas[i] * (L + float(lengths_m[i]) - self.ten0[i]) + dead
            for i in range(N_CHAMBERS)
        ]

    def reset(self, gauge_pa: list[float], lengths_m, ten0_m, valves: list[int], h: float) -> None:
        """Chambers at ``gauge_pa`` [Pa] with the tendon lengths [m] now and at the straight
        reference pose; ``h`` [s] is the physics step."""
        self.ten0 = [float(x) for x in ten0_m]
        vols = self.volumes_from_lengths(lengths_m)
        for i in range(N_CHAMBERS):
            self.p_abs[i] = self.p_prev[i] = self.p_atm + float(gauge_pa[i])
            self.volume[i] = self.volume_prev[i] = vols[i]
            self.mass[i] = self.gas.mass(self.p_abs[i], vols[i])
            self.valve[i] = int(valves[i])
            self._requested[i] = int(valves[i])
            self._pending[i] = []
            self.setpoint_abs[i] = None
            self.valve_mass[i] = 0.0
        self.k = 0
        self.h = float(h)

    @property
    def t(self) -> float:
        """Time since reset [s]."""
        return self.k * self.h

    def gauge(self) -> list[float]:
        return [p - self.p_atm for p in self.p_abs]

    # ---- commands -----------------------------------------------------------------------
    def command_valves(self, states: list[int], later_s: float = 0.0) -> None:
        """Valve states requested now, or ``later_s`` [s] from now (a switch then lands
        ``later_s`` + the valve delay from now: a command that reached the board within a
        period, as calibration replays it)."""
        for i in range(N_CHAMBERS):
            self.setpoint_abs[i] = None
            self._request(i, int(states[i]), later_s)

    def command_pressures(self, setpoints_gauge_pa: list[float]) -> None:
        for i in range(N_CHAMBERS):
            sp = min(max(float(setpoints_gauge_pa[i]), 0.0), self.cfg.supply_pressure_pa)
            self.setpoint_abs[i] = self.p_atm + sp

    def _request(self, i: int, state: int, later_s: float = 0.0) -> None:
        if state == self._requested[i]:
            return
        self._requested[i] = state
        self._push(i, self.t + later_s + self.cfg.valve_delay_s, state)

    def _push(self, i: int, t_sw: float, state: int) -> None:
        if len(self._pending[i]) >= PENDING_CAPACITY:
            raise OverflowError(f"chamber {i}: over {PENDING_CAPACITY} valve switches in flight")
        self._pending[i].append((t_sw, state))

    # ---- integration --------------------------------------------------------------------
    def gas_step(self) -> list[float]:
        """Advance the gas one physics step t_k -> t_k + h with the volume extrapolated to its
        end; returns the controls for the coming physics step: the gauge pressures [Pa] at t_k.

        MuJoCo's Euler, implicit and implicitfast are semi-implicit (symplectic) Euler, the
        leapfrog with its kick at t_k: a force sampled at t_k keeps it second order (the step's
        mean, centred at t_k + h/2, would apply it half a step early). The pressure is
        continuous in time (a valve switch changes its slope, not its value), and the switch's
        instant within the step enters it through the split flow. With ``mean_force`` (RK4, whose
        stages hold ctrl over the whole step) the controls are the mean over the step instead."""
        gas, h = self.gas, self.h
        ts = self.k * h
        te = ts + h
        vent_limit = self.p_atm + gas.band
        ctrl = [0.0] * N_CHAMBERS
        for i in range(N_CHAMBERS):
            sp = self.setpoint_abs[i]
            pend = self._pending[i]
            p, m, vol = self.p_abs[i], self.mass[i], self.volume[i]
            state = self.valve[i]
            if sp is not None:
                requested = self._requested[i]
                if sp <= vent_limit:
                    want, tau = (_EXHAUST if requested != _EXHAUST else 0), 0.0
                elif (
                    requested == _HOLD
                    and state == _HOLD
                    and not pend
                    and sp - gas.band <= p <= sp + gas.band
                ):
                    want, tau = 0, 0.0  # sealed within the band: the common case
                else:
                    want, tau = regulate(
                        gas, sp, p, self.p_prev[i], m, vol, state, requested, pend, ts, h
                    )
                    if len(pend) > PENDING_CAPACITY:
                        raise OverflowError(f"chamber {i}: valve switch queue overflow")
                if want:
                    self._requested[i] = want
                    self._push(i, ts + gas.delay + tau, want)
            old, m_start = state, m
            f_new = 1.0
            while pend and te >= pend[0][0] - 1e-12:
                t_sw, state = pend.pop(0)
                f_new = min(max((te - t_sw) / h, 0.0), 1.0)
            # the volume extrapolated linearly over the step; each flow piece sees it at its
            # midpoint (the linearised trapezoidal rule's value for a volume that moves)
            dv = vol - self.volume_prev[i]
            v_end = vol + dv
            if old != state:
                m = gas.flow_step(old, m, vol + 0.5 * (1.0 - f_new) * dv, (1.0 - f_new) * h)
                m = gas.flow_step(state, m, vol + (1.0 - 0.5 * f_new) * dv, f_new * h)
            else:
                m = gas.flow_step(state, m, vol + 0.5 * dv, h)
            self.mass[i] = m
            self.valve_mass[i] += m - m_start
            self.p_prev[i] = p
            if self.mean_force:
                # trapezoidal mean over the step; the end pressure to first order in the step's
                # relative mass and volume changes
                nk = gas.n * gas.stiffening(p, vol)
                v_gas = vol + gas.c_wall * (p - self.p_atm)
                p_end = p * (1.0 + nk * ((m - m_start) / m_start - (v_end - vol) / v_gas))
                ctrl[i] = 0.5 * (p + p_end) - self.p_atm
            else:
                ctrl[i] = p - self.p_atm
            self.valve[i] = state
        self.k += 1
        return ctrl

    def follow_volume(self, lengths_m) -> None:
        """The body's chamber tendon lengths [m] at the end of the step: volumes and pressures
        at the gas mass of ``gas_step``."""
        vols = self.volumes_from_lengths(lengths_m)
        gas = self.gas
        for i in range(N_CHAMBERS):
            self.volume_prev[i] = self.volume[i]
            self.volume[i] = vols[i]
            self.p_abs[i] = gas.pressure(self.mass[i], vols[i])

    def step(self, lengths_m) -> list[float]:
        """``gas_step`` then ``follow_volume`` (the body held elsewhere); returns the controls."""
        ctrl = self.gas_step()
        self.follow_volume(lengths_m)
        return ctrl
