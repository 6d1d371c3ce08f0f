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
        if self._pending[i] and sp > self.p_atm + self.cfg.regulator_band_pa:
            return  # a switch is in flight: its effect was already predicted when it was sent
        band = self.cfg.regulator_band_pa
        p = self.p_abs[i]
        # stop on the pressure expected when a switch commanded now takes effect
        p_pred = p + self._rate[i] * self.cfg.valve_delay_s
        cur = self._requested[i]
        if sp <= self.p_atm + band:
            want = _EXHAUST
        elif cur == _INFLATE:
            want = _HOLD if p_pred >= sp - band else _INFLATE
        elif cur == _EXHAUST and p > sp - band:
            want = _HOLD if p_pred <= sp + band else _EXHAUST
        elif p < sp - band:
            want = _INFLATE
        elif p > sp + band:
            want = _EXHAUST
        else:
            want = _HOLD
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
        cfg = self.cfg
        self.t += h
        area, dead, n = self.area, cfg.dead_volume_m3, cfg.polytropic_index
        p_atm, p_sup = self.p_atm, self.p_sup
        for i in range(N_CHAMBERS):
            vented = self.valve[i] == _EXHAUST and self.p_abs[i] == p_atm
            self._regulate(i)
            pend = self._pending[i]
            while pend and self.t >= pend[0][0] - 1e-12:
                self.valve[i] = pend.pop(0)[1]
            v_new = area * float(lengths_m[i]) + dead
            state = self.valve[i]
            p_old = self.p_abs[i]
            if vented:
                # at atmosphere through an open vent: the volume may be stale, the pressure is not
                p = p_atm
                if state == _EXHAUST:
                    self.volume[i] = v_new
                    self._rate[i] = 0.0
                    continue
            else:
                p = self.p_abs[i] * (self.volume[i] / v_new) ** n  # exact at fixed mass
            if state == _INFLATE and p < p_sup:
                q = iso6358_mass_flow(
                    p_sup,
                    p,
                    cfg.inflate_conductance_m3_s_pa,
                    cfg.critical_pressure_ratio,
                    cfg.gas_temperature_k,
                )
                p = min(p + h * self._k_flow * q / v_new, p_sup)
            elif state == _EXHAUST and p > p_atm:
                q = iso6358_mass_flow(
                    p,
                    p_atm,
                    cfg.exhaust_conductance_m3_s_pa,
                    cfg.critical_pressure_ratio,
                    cfg.gas_temperature_k,
                )
                p = max(p - h * self._k_flow * q / v_new, p_atm)
            p = min(max(p, p_atm), p_sup)
            self._rate[i] = (p - p_old) / h
            self.p_abs[i] = p
            self.volume[i] = v_new
