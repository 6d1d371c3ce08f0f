"""The board's predictive pressure regulator, mirroring ``firmware/softtwin_rig/regulator.cpp``
line for line (integer arithmetic; C's truncating division on non-negative operands).

A valve command takes effect ``dead_time_us`` later. While a valve is commanded open the board
predicts the pressure at the instant a close sent now would land, from the measured pressure and
a linearised valve model (inflation dp/dt = (supply - p) / fill_time, exhaust dp/dt = -p /
vent_time, integrated over the horizon as x / (1 + x / 2), x = dt / tau), through the switch still
in flight, and closes when the prediction reaches the setpoint. A closed valve reopens once its
close has landed and the measured pressure is outside setpoint +- band. Derivation and the choice
of the band: firmware/README.md, "Pressure regulator".
"""

from __future__ import annotations

from dataclasses import dataclass

from twin.plant import ValveState

# the valve codes on the wire and in the firmware are twin.plant.ValveState's (1, 2, 3)
INFLATE, HOLD, EXHAUST = int(ValveState.INFLATE), int(ValveState.HOLD), int(ValveState.EXHAUST)
DIFF_MAX = 30000  # [10 Pa]: diff * dt stays inside int32 on the board
U32 = 0xFFFFFFFF
TAU_MAX_US = 10_000_000  # time constants up to 10 s (int32 arithmetic on the board)


@dataclass(frozen=True)
class RegulatorConfig:
    """``rig::RegulatorConfig`` (regulator.h): the board's valve model, configured, not in CAPS."""

    dead_time_us: int = 5000  # valve dead time, command to flow [us]
    fill_time_us: int = 5000  # linearised inflation time constant [us]
    vent_time_us: int = 6000  # linearised exhaust time constant [us]
    supply_dapa: int = 4000  # supply gauge pressure [10 Pa]
    tick_us: int = 1000  # the regulator's period, the shortest pulse [us]
    trim_dapa: int = 25  # a held chamber is topped up beyond this error [10 Pa]

    def __post_init__(self) -> None:
        for name, lo, hi in (("dead_time_us", 0, 65535), ("fill_time_us", 1, TAU_MAX_US),
                             ("vent_time_us", 1, TAU_MAX_US), ("tick_us", 1, 65535),
                             ("trim_dapa", 0, 32767)):  # fmt: skip
            v = getattr(self, name)
            if int(v) != v or not lo <= v <= hi:
                raise ValueError(f"{name} = {v!r} us; allowed: an integer {lo}..{hi}")
        if int(self.supply_dapa) != self.supply_dapa or not 0 < self.supply_dapa <= 32767:
            raise ValueError(f"supply_dapa = {self.supply_dapa!r}; allowed: 1..32767 (10 Pa)")


@dataclass
class ValveHistory:
    """``rig::ValveHistory``: the command last seen, the state in force before the last switch
    lands, and the switch's time [us]."""

    seen: int = EXHAUST
    before: int = EXHAUST
    t_switch: int = 0


def _pending(c: RegulatorConfig, h: ValveHistory, now: int) -> bool:
    return ((now - h.t_switch) & U32) < c.dead_time_us


def valve_delta_dapa(c: RegulatorConfig, state: int, p: int, dt_us: int) -> int:
    """Pressure change [10 Pa] over ``dt_us`` with the valve in ``state`` from ``p`` [10 Pa]."""
    if dt_us == 0 or state == HOLD:
        return 0
    dt = min(dt_us, 65535)
    diff = c.supply_dapa - p if state == INFLATE else p
    if diff <= 0:
        return 0
    diff = min(diff, DIFF_MAX)
    tau = c.fill_time_us if state == INFLATE else c.vent_time_us
    step = diff * dt // (tau + dt // 2)  # operands >= 0: floor = C's truncation
    return step if state == INFLATE else -step


def predict_dapa(c: RegulatorConfig, h: ValveHistory, command: int, p: int, now: int) -> int:
    """The predicted pressure [10 Pa] when a command sent at ``now`` would land."""
    e = (now - h.t_switch) & U32
    left = c.dead_time_us - e if e < c.dead_time_us else 0
    p1 = p + valve_delta_dapa(c, h.before, p, left)
    return p1 + valve_delta_dapa(c, command, p1, c.dead_time_us - left)


def improves(c: RegulatorConfig, state: int, p: int, sp: int) -> bool:
    """Whether the shortest pulse (one tick of flow) in ``state`` brings ``p`` closer to
    ``sp`` than it is: a held chamber is never pushed past its setpoint by more than it was off,
    so trimming cannot cycle."""
    err = sp - p if sp > p else p - sp
    step = valve_delta_dapa(c, state, p, c.tick_us)
    step = -step if step < 0 else step
    return step < 2 * err


def note_switch(c: RegulatorConfig, h: ValveHistory, state: int, now: int) -> None:
    """Record a switch to ``state`` at ``now`` [us]."""
    h.before = h.before if _pending(c, h, now) else h.seen
    h.seen = state
    h.t_switch = now & U32


def regulate_chamber(
    c: RegulatorConfig, h: ValveHistory, command: int, sp: int, p: int, band: int, now: int
) -> int:
    """The valve state for setpoint ``sp`` > 0 and pressure ``p`` [10 Pa]; updates ``h``."""
    if command != h.seen:
        note_switch(c, h, command, now)  # switched elsewhere (SET_VALVES)
    landed = not _pending(c, h, now)
    want = command
    if command == INFLATE:
        # close when the flow reaches the setpoint by the time a close sent now lands; reverse
        # at once when the (landed) flow has already left the band on the other side
        if predict_dapa(c, h, command, p, now) >= sp:
            want = EXHAUST if landed and p > sp + band else HOLD
    elif command == EXHAUST:
        if predict_dapa(c, h, command, p, now) <= sp:
            want = INFLATE if landed and p < sp - band else HOLD
    elif landed:  # sealed: reopen once the close has landed when the shortest pulse helps:
        # at once outside the band, within it beyond the trim once quiet for another dead time
        quiet = ((now - h.t_switch) & U32) >= 2 * c.dead_time_us
        reach = c.trim_dapa if quiet else band
        if p < sp - reach and improves(c, INFLATE, p, sp):
            want = INFLATE
        elif p > sp + reach and improves(c, EXHAUST, p, sp):
            want = EXHAUST
    if want != command:
        note_switch(c, h, want, now)
    return want
