"""Pump, 3/3 valves and chamber gas: ISO 6358 orifice flow into a volume that follows the chamber.

Per chamber the state is the absolute pressure p [Pa] of a gas volume V = A * L_tendon + V_dead.
With polytropic index n and inflow at the supply temperature T0,

    dp/dt = n / V * (R T0 q_m - p dV/dt),

q_m the mass flow through the open valve path (supply -> chamber when inflating, chamber ->
atmosphere when exhausting, none when holding). ISO 6358: q_m = C rho0 p_up sqrt(T0/T_up) phi(r),
r = p_down / p_up, phi = 1 for r <= b (choked), sqrt(1 - ((r - b) / (1 - b))^2) above, and a
linear laminar branch for r > 0.999 (ISO 6358-3) so the flow has a finite slope at r -> 1.

The volume term is integrated exactly (p V^n constant at fixed mass) and the flow term explicitly
with a step limiter: a step never carries p past the upstream pressure it flows toward, which keeps
the explicit update stable when the laminar time constant is shorter than the step.
Pressures stay within [atmosphere, atmosphere + supply].

Valves switch ``valve_delay_s`` after they are commanded, at any instant (a switch that lands
within a step splits that step's flow). In pressure mode an inner regulator picks the valve
state from the setpoint: it predicts the pressure at the moment a switch sent now would land
(integrating the flow through the switches still in flight, as the chamber itself is integrated)
and closes a flowing valve exactly when that prediction crosses the setpoint, so neither the
delay nor a pulse shorter than it makes it overshoot; a closed valve reopens when the pressure
leaves +- ``regulator_band_pa``. A setpoint within the band of atmosphere vents the chamber.

Plain Python floats on purpose: six scalars per step are cheaper than numpy's per-call overhead.
"""

from __future__ import annotations

import math

from twin.physics.config import PneumaticsConfig
from twin.plant import N_CHAMBERS, ValveState

R_AIR = 287.05  # specific gas constant of air [J/(kg K)]
RHO0 = 1.185  # ISO 6358 reference density [kg/m^3] at 100 kPa, 293.15 K
LAMINAR_RATIO = 0.999

_INFLATE, _HOLD, _EXHAUST = int(ValveState.INFLATE), int(ValveState.HOLD), int(ValveState.EXHAUST)


def iso6358_mass_flow(
    p_up: float, p_down: float, conductance: float, b: float, t_up: float = 293.15
) -> float:
    """Mass flow [kg/s] from p_up to p_down [Pa absolute] through conductance C [m^3/(s Pa)]."""
    if p_up <= p_down:
        return 0.0
    r = p_down / p_up
    q_choked = conductance * RHO0 * p_up * math.sqrt(293.15 / t_up)
    if r <= b:
        return q_choked
    if r <= LAMINAR_RATIO:
        x = (r - b) / (1.0 - b)
        return q_choked * math.sqrt(1.0 - x * x)
    x = (LAMINAR_RATIO - b) / (1.0 - b)
    return q_choked * math.sqrt(1.0 - x * x) * (1.0 - r) / (1.0 - LAMINAR_RATIO)


def regulator_decision(
    sp: float, p_pred: float, requested: int, rate: float, h: float, band: float
) -> tuple[int, float]:
    """The regulator's next request; pressures absolute [Pa].

    ``p_pred``: the pressure predicted for the moment a switch requested now takes effect (one
    valve delay ahead, through the switches still in flight); ``requested``: the last state asked
    for; ``rate``: dp/dt [Pa/s] of that state at ``p_pred``. Returns (state, tau): switch to
    ``state`` tau [s] after that moment (0 <= tau < h), or (0, 0.0) for no new request. A flowing
    valve closes on the setpoint itself, interpolated within the step ``h``; a closed one reopens
    when the pressure leaves +- ``band``.
    """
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


def _flow_rate(state: int, p: float, vol: float, gas: tuple) -> float:
    """dp/dt [Pa/s] from the flow alone with the valve in ``state`` at p [Pa abs], vol [m^3]."""
    p_atm, p_sup, k_flow, c_in, c_out, b, temp = gas
    if state == _INFLATE:
        return k_flow * iso6358_mass_flow(p_sup, p, c_in, b, temp) / vol
    if state == _EXHAUST:
        return -k_flow * iso6358_mass_flow(p, p_atm, c_out, b, temp) / vol
    return 0.0


def _predict(
    p: float, vol: float, state: int, pend: list, ts: float, t_end: float, h: float, gas: tuple
) -> float:
    """Pressure [Pa abs] at ``t_end`` from ``p`` at ``ts`` through the switches in ``pend``,
    in explicit steps of at most ``h`` as the chamber is integrated (volume held)."""
    p_atm, p_sup = gas[0], gas[1]
    t_seg, s_seg = ts, state
    for t_next, s_next in (*pend, (t_end, 0)):
        t_flow = t_next - t_seg
        if t_flow > 1e-12 and s_seg != _HOLD:
            pieces = max(1, math.ceil(t_flow / h - 1e-9))
            dtp = t_flow / pieces
            for _ in range(pieces):
                p = min(max(p + dtp * _flow_rate(s_seg, p, vol, gas), p_atm), p_sup)
        t_seg, s_seg = t_next, s_next
    return p


def _regulate(
    sp: float,
    p: float,
    vol: float,
    state: int,
    requested: int,
    pend: list,
    ts: float,
    h: float,
    delay: float,
    band: float,
    gas: tuple,
) -> tuple[int, float]:
    """The regulator's request at ``ts`` [s] for setpoint ``sp`` [Pa abs] (see the module doc);
    may queue an extra switch in ``pend`` for a pulse shorter than a step."""
    if requested == _HOLD and (state == _HOLD or pend):
        # sealed, or closing: reopen only once closed and outside the band, so that a
        # prediction error cannot chain pulses while it closes
        if pend or sp - band <= p <= sp + band:
            return 0, 0.0
        want = _INFLATE if p < sp else _EXHAUST
        rate = _flow_rate(want, p, vol, gas)
        if rate != 0.0 and (sp - p) / rate < h:
            pend.append((ts + delay, want))
            return _HOLD, (sp - p) / rate
        return want, 0.0
    p_pred = _predict(p, vol, state, pend, ts, ts + delay, h, gas)
    rate = _flow_rate(requested, p_pred, vol, gas)
    return regulator_decision(sp, p_pred, requested, rate, h, band)


class Pneumatics:
    """Six chambers with their valves; call ``step`` once per pneumatic step."""

    def __init__(self, cfg: PneumaticsConfig, chamber_area_m2: float) -> None:
        self.cfg = cfg
        self.area = chamber_area_m2
        self.p_atm = cfg.atmosphere_pa
        self.p_sup = cfg.atmosphere_pa + cfg.supply_pressure_pa
        self._k_flow = cfg.polytropic_index * R_AIR * cfg.gas_temperature_k
        self.p_abs = [self.p_atm] * N_CHAMBERS
        self.volume = [0.0] * N_CHAMBERS
        self.valve = [_EXHAUST] * N_CHAMBERS  # applied
        # switch commands still travelling through the valve delay, oldest first
        self._pending: list[list[tuple[float, int]]] = [[] for _ in range(N_CHAMBERS)]
        self.setpoint_abs: list[float | None] = [None] * N_CHAMBERS  # pressure mode when set
        self._requested = [_EXHAUST] * N_CHAMBERS  # what the regulator or the user last asked
        self.t = 0.0

    # ---- state --------------------------------------------------------------------------
    def reset(self, gauge_pa: list[float], volumes_m3: list[float], valves: list[int]) -> None:
        for i in range(N_CHAMBERS):
            self.p_abs[i] = min(max(self.p_atm + gauge_pa[i], self.p_atm), self.p_sup)
            self.volume[i] = volumes_m3[i]
            self.valve[i] = int(valves[i])
            self._requested[i] = int(valves[i])
            self._pending[i] = []
            self.setpoint_abs[i] = None
        self.t = 0.0

    def gauge(self) -> list[float]:
        return [p - self.p_atm for p in self.p_abs]

    def volumes_from_lengths(self, lengths_m) -> list[float]:
        dead = self.cfg.dead_volume_m3
        return [self.area * float(length) + dead for length in lengths_m]

    # ---- commands -----------------------------------------------------------------------
    def command_valves(self, states: list[int]) -> None:
        for i in range(N_CHAMBERS):
            self.setpoint_abs[i] = None
            self._request(i, int(states[i]))

    def command_pressures(self, setpoints_gauge_pa: list[float]) -> None:
        for i in range(N_CHAMBERS):
            sp = min(max(float(setpoints_gauge_pa[i]), 0.0), self.cfg.supply_pressure_pa)
            self.setpoint_abs[i] = self.p_atm + sp

    def _request(self, i: int, state: int) -> None:
        if state == self._requested[i]:
            return
        self._requested[i] = state
        self._pending[i].append((self.t + self.cfg.valve_delay_s, state))

    # ---- integration --------------------------------------------------------------------
    def quiescent(self) -> bool:
        """True when every chamber is vented at atmosphere with nothing pending.

        Such chambers stay at atmosphere whatever the body does, so the caller may step the
        physics without calling ``step`` (the volumes are refreshed when a chamber wakes up).
        """
        p_atm, lim = self.p_atm, self.p_atm + self.cfg.regulator_band_pa
        for i in range(N_CHAMBERS):
            sp = self.setpoint_abs[i]
            if (
                self.valve[i] != _EXHAUST
                or self._pending[i]
                or self.p_abs[i] != p_atm
                or (sp is not None and sp > lim)
            ):
                return False
        return True

    def idle(self, h: float) -> None:
        """Let ``h`` [s] pass while ``quiescent()``."""
        self.t += h

    def step(self, h: float, lengths_m) -> None:
        """Advance ``h`` [s] with the chamber tendon lengths [m] at the end of the step."""
        self.advance(h, 1, lengths_m, lengths_m)

    def advance(self, h: float, substeps: int, lengths_start, lengths_end) -> None:
        """Advance ``substeps`` steps of ``h`` [s] while the chamber tendon lengths [m] move
        linearly from ``lengths_start`` to ``lengths_end``.

        Chamber by chamber with local variables: this inner loop is the twin's hot path.
        """
        cfg = self.cfg
        t0 = self.t
        area, dead, n = self.area, cfg.dead_volume_m3, cfg.polytropic_index
        p_atm, p_sup, k_flow = self.p_atm, self.p_sup, self._k_flow
        c_in, c_out = cfg.inflate_conductance_m3_s_pa, cfg.exhaust_conductance_m3_s_pa
        b, temp = cfg.critical_pressure_ratio, cfg.gas_temperature_k
        band, delay = cfg.regulator_band_pa, cfg.valve_delay_s
        vent_limit = p_atm + band
        flow = iso6358_mass_flow
        gas = (p_atm, p_sup, k_flow, c_in, c_out, b, temp)
        valve, p_abs, pending, setpoint = self.valve, self.p_abs, self._pending, self.setpoint_abs
        for i in range(N_CHAMBERS):
            sp = setpoint[i]
            pend = pending[i]
            if (
                valve[i] == _EXHAUST
                and p_abs[i] == p_atm
                and not pend
                and (sp is None or sp <= vent_limit)
            ):
                continue  # vented and staying so; the volume is refreshed when it wakes up
            l0 = float(lengths_start[i])
            dl = float(lengths_end[i]) - l0
            p = p_abs[i]
            vol = self.volume[i]
            requested = self._requested[i]
            state = valve[i]
            for j in range(substeps):
                ts = t0 + j * h
                te = ts + h
                if sp is not None:
                    if sp <= vent_limit:
                        want, tau = (_EXHAUST if requested != _EXHAUST else 0), 0.0
                    elif (
                        requested == _HOLD
                        and state == _HOLD
                        and not pend
                        and (sp - band <= p <= sp + band)
                    ):
                        want = 0  # sealed within the band: the common case, kept inline
                    else:
                        want, tau = _regulate(
                            sp, p, vol, state, requested, pend, ts, h, delay, band, gas
                        )
                    if want:
                        requested = want
                        pend.append((ts + delay + tau, want))
                old = state
                f_new = 1.0
                while pend and te >= pend[0][0] - 1e-12:
                    t_sw, state = pend.pop(0)
                    f_new = min(max((te - t_sw) / h, 0.0), 1.0)
                v_new = area * (l0 + dl * (j + 1) / substeps) + dead
                if p == p_atm and old == _EXHAUST and state == _EXHAUST:
                    vol = v_new
                    continue  # vented: stays at atmosphere
                p = p * (vol / v_new) ** n  # exact at fixed mass
                vol = v_new
                dp = 0.0
                shares = ((old, 1.0 - f_new), (state, f_new)) if old != state else ((state, 1.0),)
                for s_flow, share in shares:
                    if share <= 0.0:
                        continue
                    if s_flow == _INFLATE and p < p_sup:
                        dp += share * h * k_flow * flow(p_sup, p, c_in, b, temp) / v_new
                    elif s_flow == _EXHAUST and p > p_atm:
                        dp -= share * h * k_flow * flow(p, p_atm, c_out, b, temp) / v_new
                p = min(max(p + dp, p_atm), p_sup)
            p_abs[i] = p
            self.volume[i] = vol
            self._requested[i] = requested
            valve[i] = state
        self.t = t0 + h * substeps
