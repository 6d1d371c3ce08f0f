"""The board's predictive pressure regulator, mirroring ``firmware/softtwin_rig/regulator.cpp``
line for line (integer arithmetic; C's truncating division on non-negative operands).

A valve command takes effect ``dead_time_us`` later. While a valve is commanded open the board
predicts the pressure at the instant a close sent now would land, from the measured pressure and
a linearised valve model (inflation dp/dt = (supply - p) / fill_time, exhaust dp/dt = -p /
vent_time, integrated over the horizon as x / (1 + x / 2), x = dt / tau), through the switch still
in flight, and closes when the prediction reaches the setpoint. A closed valve reopens once its
close has landed and the measured pressure is more than ``trim_dapa`` off the setpoint (outside
the band at once, within it once quiet for another dead time), in a direction whose shortest pulse
brings it closer. Derivation and the choice of the band: firmware/README.md, "Pressure regulator".

It lives in twin.physics (not twin.rig.board, which re-exports it) so that the twin can actuate
its valves as the board does (``pneumatics.actuation = "board"``, :class:`BoardActuation`); the
sketch's ADC conversion is here too (:func:`adc_counts`, :func:`counts_to_dapa`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from twin.physics.fields import ConfigError
from twin.plant import N_CHAMBERS, Command, InitialState, Plant, ValveState

if TYPE_CHECKING:
    from twin.physics.config import TwinConfig
    from twin.physics.sections import PneumaticsConfig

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


# ---- the sketch around it: the ADC and the per-chamber loop of rig::Core::regulate ---------------
ADC_FULL_MV = 5000.0  # AVCC = AREF = 5 V
ADC_COUNTS = 1024


def adc_counts(gauge_pa: float) -> int:
    """The 10-bit count of the rig's sensor (0.5 V + 40 mV/kPa, ratiometric) at ``gauge_pa``."""
    mv = min(ADC_FULL_MV, max(0.0, 500.0 + 4000.0 * gauge_pa / 100e3))
    return min(ADC_COUNTS - 1, int(mv * ADC_COUNTS / ADC_FULL_MV))


def counts_to_dapa(counts: int) -> int:
    """The sketch's ``counts_to_dapa``: the count's middle in 10 Pa, rounded half away."""
    num = (counts * 10 - 1019) * 10000
    return (num + 4096) >> 13 if num >= 0 else -((-num + 4096) >> 13)


class BoardActuation:
    """The board's regulator on six chambers (``rig::Core::regulate_one``): setpoints [10 Pa],
    the valve states it commands, one :meth:`tick` per regulator period on fresh samples."""

    def __init__(self, c: RegulatorConfig, band_dapa: int, valves: list[int], now_us: int) -> None:
        self.c, self.band = c, int(band_dapa)
        self.valves = [int(v) for v in valves]
        self.hist = [ValveHistory(v, v, (now_us - c.dead_time_us) & U32) for v in self.valves]
        self.setpoints = [0] * len(self.valves)
        self.active = True  # False after a valve command (the board's mode 0): no regulation
        self.delay_s = 0.0  # pneumatics.board_command_delay_s: pressure commands arrive late
        self._due: list[tuple[float, list[float]]] = []  # (arrival [s], setpoints [Pa])
        self._next_s = 0.0  # the next tick's time [s] (after tick_pa at t: t + one tick)

    @classmethod
    def of(cls, pc: PneumaticsConfig, valves: list[int], held_pa: list[float]) -> BoardActuation:
        """The board of ``pneumatics.board_*`` at time 0 holding ``held_pa`` [Pa gauge]."""
        c = RegulatorConfig(
            dead_time_us=round(pc.board_dead_time_s * 1e6),
            fill_time_us=round(pc.board_fill_time_s * 1e6),
            vent_time_us=round(pc.board_vent_time_s * 1e6),
            supply_dapa=round(pc.board_supply_pa / 10.0),
            tick_us=round(pc.board_tick_s * 1e6),
            trim_dapa=round(pc.board_trim_pa / 10.0),
        )
        board = cls(c, round(pc.board_band_pa / 10.0), valves, 0)
        board.delay_s = float(pc.board_command_delay_s)
        board.setpoints = [round(p / 10.0) for p in held_pa]
        return board

    def command(self, pressures: bool, values: list[float], t_s: float | None = None) -> None:
        """A host command: pressure setpoints [Pa gauge] (regulate), or valve states (the
        board's SET_VALVES: it stops regulating and keeps them). With a ``delay_s``, setpoints
        take effect at the first tick from ``t_s + delay_s`` on (``tick_pa``), in order;
        ``t_s`` [s] defaults to the next tick's time (a command between two ticks)."""
        if pressures and self.delay_s > 0.0:
            at = self._next_s if t_s is None else t_s
            self._due.append((at + self.delay_s, [float(v) for v in values]))
            return
        self._due.clear()  # valves, or no delay: at once, and nothing older lands after it
        self.active = pressures
        if pressures:
            self.setpoints = [max(0, min(32767, round(float(v) / 10.0))) for v in values]
        else:
            self.valves = [int(v) for v in values]

    def tick_pa(self, pressures_pa: list[float], t_s: float) -> bool:
        """:meth:`tick` on gauge pressures [Pa] as the sketch's ADC reads them, at ``t_s`` [s];
        whether a valve changed."""
        self._next_s = t_s + self.c.tick_us * 1e-6
        while self._due and self._due[0][0] <= t_s + 1e-9:  # the host's command has arrived
            self.active = True
            self.setpoints = [max(0, min(32767, round(v / 10.0))) for v in self._due.pop(0)[1]]
        before = list(self.valves)
        dapa = [counts_to_dapa(adc_counts(float(p))) for p in pressures_pa]
        return self.tick(dapa, round(t_s * 1e6) & U32) != before

    def tick(self, pressures_dapa: list[int], now_us: int) -> list[int]:
        """Regulate every chamber at ``now_us`` [us] on ``pressures_dapa``; the valve states."""
        if not self.active:
            return self.valves
        c = self.c
        for i, (sp, p) in enumerate(zip(self.setpoints, pressures_dapa, strict=True)):
            h = self.hist[i]
            if sp <= 0:
                if self.valves[i] != h.seen:
                    note_switch(c, h, self.valves[i], now_us)
                if h.seen != EXHAUST:
                    note_switch(c, h, EXHAUST, now_us)
                self.valves[i] = EXHAUST
            else:
                self.valves[i] = regulate_chamber(c, h, self.valves[i], sp, p, self.band, now_us)
        return self.valves


def board_run_config(cfg: TwinConfig) -> TwinConfig:
    """The config a board-actuated twin runs: its control period is one board tick, its physics
    step at most that (a whole number of them per tick), the sensor line's UART time added to
    the sensor latency. Raises ConfigError (one line, naming both keys) when the periods do not
    divide: refused, not rounded."""
    pc, sim = cfg.pneumatics, cfg.sim
    tick = pc.board_tick_s
    dt = min(sim.physics_dt_s, tick)
    for name, value, unit, other in (
        ("pneumatics.board_tick_s", tick, dt, "sim.physics_dt_s"),
        ("sim.control_period_s", sim.control_period_s, tick, "pneumatics.board_tick_s"),
    ):
        if abs(value / unit - round(value / unit)) > 1e-6:
            raise ConfigError(
                f"{name} = {value:g} s; allowed: a whole multiple of {other} = {unit:g} s",
                keys=(name, other),
            )
    return cfg.with_overrides({
        "sim.physics_dt_s": dt,
        "sim.control_period_s": tick,
        # on the physics step's grid, as the twin's latency ring is
        "sensor.latency_s": round((cfg.sensor.latency_s + pc.board_sensor_line_s) / dt) * dt,
    })  # fmt: skip


def held_by_board(plant: Plant, pc: PneumaticsConfig, held: list[float], settle_s: float) -> bool:
    """A board-actuated twin's reset as the rig's (``RigPlant.reset``) to the pressures ``held``
    [Pa], through the plant interface only: from exhaust, the setpoints ramped over
    ``pc.board_hold_ramp_s`` one control period at a time, then held ``settle_s`` [s], all
    through the board's regulator, so that a chamber the board holds in a limit cycle (a valve
    slower than its dead time) is released as it is on the rig, not at rest at its setpoint.
    The caller restarts its clock after it. False (nothing done) without board actuation,
    without a held chamber or with a ramp of 0."""
    if pc.actuation != "board" or pc.board_hold_ramp_s <= 0.0 or max(held) <= 0.0:
        return False
    plant.reset(InitialState((0.0,) * N_CHAMBERS, settle_s))
    n_ramp = max(1, round(pc.board_hold_ramp_s / plant.control_period_s))
    n_hold = round(settle_s / plant.control_period_s)
    for k in range(1, n_ramp + n_hold + 1):
        plant.write(Command.pressures([p * min(k, n_ramp) / n_ramp for p in held]))
        plant.advance()
    return True
