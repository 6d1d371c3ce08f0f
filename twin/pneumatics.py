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

Valves switch ``valve_delay_s`` after they are commanded. In pressure mode an inner regulator picks
the valve state from the setpoint with a hold band of +- ``regulator_band_pa``, deciding on the
pressure predicted one valve delay ahead (p + dp/dt * delay) so that the delay does not make it
overshoot by a whole delay's worth of flow.

Plain Python floats on purpose: six scalars per step are cheaper than numpy's per-call overhead.
"""

from __future__ import annotations

import math

from twin.config import PneumaticsConfig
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


def regulator_decision(sp: float, p: float, rate: float, requested: int, in_flight: bool,
                       p_atm: float, band: float, delay: float) -> int:
    """Valve state the pressure regulator asks for (0: no new request); pressures absolute [Pa].

    It stops on the pressure expected when a switch commanded now takes effect, p + dp/dt * delay,
    and sends nothing while a switch is in flight (its effect was predicted when it was sent).
    """
    if sp <= p_atm + band:
        return _EXHAUST
    if in_flight:
        return 0
    p_pred = p + rate * delay
    if requested == _INFLATE:
        return _HOLD if p_pred >= sp - band else _INFLATE
    if requested == _EXHAUST and p > sp - band:
        return _HOLD if p_pred <= sp + band else _EXHAUST
    if p < sp - band:
        return _INFLATE
    if p > sp + band:
        return _EXHAUST
    return _HOLD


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
        self._rate = [0.0] * N_CHAMBERS  # dp/dt over the last step [Pa/s], for the regulator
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
            self._rate[i] = 0.0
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

    def _regulate(self, i: int) -> None:
        sp = self.setpoint_abs[i]
        if sp is None:
            return
        want = regulator_decision(sp, self.p_abs[i], self._rate[i], self._requested[i],
                                  bool(self._pending[i]), self.p_atm, self.cfg.regulator_band_pa,
                                  self.cfg.valve_delay_s)
        if want:
            self._request(i, want)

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
        self.t = t0 + h * substeps
        area, dead, n = self.area, cfg.dead_volume_m3, cfg.polytropic_index
        p_atm, p_sup, k_flow = self.p_atm, self.p_sup, self._k_flow
        c_in, c_out = cfg.inflate_conductance_m3_s_pa, cfg.exhaust_conductance_m3_s_pa
        b, temp = cfg.critical_pressure_ratio, cfg.gas_temperature_k
        band, delay = cfg.regulator_band_pa, cfg.valve_delay_s
        vent_limit = p_atm + band
        valve, p_abs, pending, setpoint = self.valve, self.p_abs, self._pending, self.setpoint_abs
        for i in range(N_CHAMBERS):
            sp = setpoint[i]
            pend = pending[i]
            if (valve[i] == _EXHAUST and p_abs[i] == p_atm and not pend
                    and (sp is None or sp <= vent_limit)):
                continue  # vented and staying so; the volume is refreshed when it wakes up
            l0 = float(lengths_start[i])
            dl = float(lengths_end[i]) - l0
            p = p_abs[i]
            vol = self.volume[i]
            rate = self._rate[i]
            requested = self._requested[i]
            state = valve[i]
            for j in range(1, substeps + 1):
                t = t0 + j * h
                vented = state == _EXHAUST and p == p_atm
                if sp is not None:
                    want = regulator_decision(sp, p, rate, requested, bool(pend), p_atm, band,
                                              delay)
                    if want and want != requested:
                        requested = want
                        pend.append((t + delay, want))
                while pend and t >= pend[0][0] - 1e-12:
                    state = pend.pop(0)[1]
                v_new = area * (l0 + dl * j / substeps) + dead
                p_old = p
                if vented:
                    p = p_atm
                    if state == _EXHAUST:
                        vol, rate = v_new, 0.0
                        continue
                else:
                    p = p * (vol / v_new) ** n  # exact at fixed mass
                if state == _INFLATE and p < p_sup:
                    p = min(p + h * k_flow * iso6358_mass_flow(p_sup, p, c_in, b, temp) / v_new, p_sup)
                elif state == _EXHAUST and p > p_atm:
                    p = max(p - h * k_flow * iso6358_mass_flow(p, p_atm, c_out, b, temp) / v_new, p_atm)
                p = min(max(p, p_atm), p_sup)
                rate = (p - p_old) / h
                vol = v_new
            p_abs[i] = p
            self.volume[i] = vol
            self._rate[i] = rate
            self._requested[i] = requested
            valve[i] = state
        self.t = t0 + h * substeps
