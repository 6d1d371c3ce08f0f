"""The firmware's protocol and safety state machine, mirrored in Python for the virtual rig.

Protocol v2's controller on the board (CTRL_* messages, the step at each tick) is a ``V2Part``
injected at construction (``RigCore(..., v2=twin.rig.board.onboard.OnBoard)``), used when the
board's CAPS says version 2; this module does not import it. The methods without an underscore
(``ack``, ``error``, ``trip``, ``regulate``, ``fitted``, ``has_sensor``, ``link_ok``,
``not_armed_code``) are what that part may call.

Line for line the logic of ``firmware/softtwin_rig/rig_core.cpp``; integer arithmetic only, so the
emulator and the board emit the same bytes for the same inputs (checked by the scenario vectors in
``tests/vectors/scenario.txt``). Times are board microseconds as unsigned 32-bit (wrapping).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from twin.rig.board.regulator import (
    EXHAUST,
    INFLATE,
    RegulatorConfig,
    ValveHistory,
    note_switch,
    regulate_chamber,
)
from twin.rig.protocol import codec
from twin.rig.protocol.codec import Caps, ErrorCode, Fault, MsgType, RigState
from twin.rig.protocol.framing import Deframer

U32 = 0xFFFFFFFF
MODE_VALVES, MODE_PRESSURE, MODE_CTRL = 0, 1, 2
SENSOR_LINE_MAX = 40
HOST_BODY_LEN = {
    MsgType.HELLO: 1,
    MsgType.PING: 4,
    MsgType.ARM: 0,
    MsgType.DISARM: 0,
    MsgType.SET_VALVES: codec.N_CHAMBERS,
    MsgType.SET_PRESSURES: 2 * codec.N_CHAMBERS,
    MsgType.EXHAUST_ALL: 0,
}


def _elapsed(now: int, then: int) -> int:
    return (now - then) & U32


def _due(now: int, at: int) -> bool:
    return ((now - at) & U32) < 0x80000000


def parse_fixed2(text: str) -> int | None:
    """'-12.3' -> -1230 (hundredths); at most 3 integer and 2 fraction digits, else None."""
    neg = text.startswith("-")
    if neg:
        text = text[1:]
    whole, dot, frac = text.partition(".")
    if not (1 <= len(whole) <= 3) or not whole.isdigit() or not whole.isascii():
        return None
    if dot and (not (1 <= len(frac) <= 2) or not frac.isdigit() or not frac.isascii()):
        return None
    v = int(whole) * 100 + (int(frac.ljust(2, "0")) if frac else 0)
    return -v if neg else v


def parse_sensor_line(line: str) -> tuple[int, int] | None:
    """``ORI,<angle_deg>,<direction_deg>*HH`` (without '$' and newline) -> (angle, dir) [cdeg]."""
    if len(line) < 4 or line[-3] != "*":
        return None
    body, cs_text = line[:-3], line[-2:]
    if any(c not in "0123456789ABCDEFabcdef" for c in cs_text):
        return None
    cs = int(cs_text, 16)
    x = 0
    for ch in body:
        x ^= ord(ch)
    if x != cs or not body.startswith("ORI,"):
        return None
    parts = body[4:].split(",")
    if len(parts) != 2:
        return None
    angle, direction = parse_fixed2(parts[0]), parse_fixed2(parts[1])
    if angle is None or direction is None or not 0 <= angle <= 18000:
        return None
    if not -18000 <= direction <= 18000:
        return None
    if direction == 18000:
        direction = -18000
    return angle, direction


def format_sensor_line(angle_deg: float, direction_deg: float) -> bytes:
    """The orientation sensor's line for one sample, as the board receives it on Serial1."""
    body = f"ORI,{min(max(angle_deg, 0.0), 180.0):.2f},{direction_deg:.2f}"
    x = 0
    for ch in body:
        x ^= ord(ch)
    return f"${body}*{x:02X}\r\n".encode()


class V2Part(Protocol):
    """The board's protocol-v2 part (the controller on the board), held by a ``RigCore``."""

    def handle(self, mtype: int, seq: int, body: bytes, now: int) -> bool:
        """A CTRL_* message; True when accepted (the core then feeds the watchdog)."""
        ...

    def step(self, now: int) -> None:
        """The controller's step at a telemetry tick (mode MODE_CTRL, armed)."""
        ...

    def status(self) -> codec.CtrlStatus:
        """CTRL_STATUS of the last step, sent after the telemetry frame."""
        ...


class RigCore:
    """Board state: valves, arming, latched faults, watchdog, limits, sensor link, telemetry."""

    def __init__(
        self,
        cfg: Caps,
        now_us: int,
        write: Callable[[bytes], None],
        regulator: RegulatorConfig | None = None,
        v2: Callable[[RigCore], V2Part] | None = None,
    ) -> None:
        self.cfg = cfg
        self.reg = RegulatorConfig() if regulator is None else regulator
        self._write = write
        self._deframer = Deframer()
        self.state = RigState.DISARMED
        self.faults = 0
        self.mode = MODE_VALVES
        self.valves = [EXHAUST] * codec.N_CHAMBERS
        self.setpoints = [0] * codec.N_CHAMBERS
        self.pressures = [0] * codec.N_CHAMBERS
        t_landed = (now_us - self.reg.dead_time_us) & U32  # nothing in flight at boot
        self.history = [ValveHistory(EXHAUST, EXHAUST, t_landed) for _ in range(6)]
        self.angle_cdeg = 0
        self.direction_cdeg = 0
        self.have_sample = False
        self.last_sample_us = now_us & U32
        self.sample_count = 0
        self.last_cmd_us = now_us & U32
        self.last_host_seq = 0
        self.rx_bad_frames = 0
        self.sensor_bad_lines = 0
        self.tx_seq = 0
        self.next_tx_us = (now_us + cfg.telemetry_period_us) & U32
        self._line: list[str] | None = None
        # v3: when the valve states last changed (any cause) and how often, for the telemetry
        self._noted = list(self.valves)
        self.valves_since_us = now_us & U32
        self.valve_changes = 0
        # protocol v2 without its part injected: the CTRL_* messages are unknown types
        self.onboard = v2(self) if v2 is not None and cfg.protocol_version >= 2 else None

    # ---- inputs -------------------------------------------------------------------------------
    def on_host_bytes(self, data: bytes, now_us: int) -> None:
        before = self._deframer.stats.bad_frames
        payloads = self._deframer.feed(data)
        self._bump_bad(self._deframer.stats.bad_frames - before)
        for p in payloads:
            if len(p) < 5:
                self._bump_bad(1)
                continue
            try:
                mtype, seq, body = codec.check(p)
            except codec.CodecError:
                self._bump_bad(1)
                continue
            self._handle(mtype, seq, body, now_us & U32)
            self._note_valves(now_us & U32)

    def on_sensor_bytes(self, data: bytes, now_us: int) -> None:
        for b in data:
            ch = chr(b)
            if ch == "$":
                if self._line is not None:
                    self._bad_line()
                self._line = []
            elif ch == "\n":
                if self._line is not None:
                    sample = parse_sensor_line("".join(self._line))
                    self._line = None
                    if sample is None:
                        self._bad_line()
                    else:
                        self.angle_cdeg, self.direction_cdeg = sample
                        self.have_sample = True
                        self.last_sample_us = now_us & U32
                        self.sample_count = (self.sample_count + 1) & 0xFFFF
            elif ch == "\r":
                pass
            elif self._line is not None:
                self._line.append(ch)
                if len(self._line) > SENSOR_LINE_MAX:
                    self._line = None
                    self._bad_line()

    def set_pressure_dapa(self, chamber: int, value: int) -> None:
        """Latest reading of chamber's pressure sensor [10 Pa], clamped to int16."""
        self.pressures[chamber] = max(-32767, min(32767, int(value)))

    def poll(self, now_us: int) -> None:
        """Run the safety checks and the regulator; send telemetry when due. Call often."""
        now = now_us & U32
        if self.state == RigState.ARMED:
            if not self.link_ok(now):
                self.trip(Fault.SENSOR_LINK, now)
            elif _elapsed(now, self.last_cmd_us) > self.cfg.watchdog_ms * 1000:
                self.trip(Fault.WATCHDOG, now)
            elif self.angle_cdeg > self.cfg.angle_limit_cdeg:
                self.trip(Fault.ANGLE_LIMIT, now)
            elif self._pressure_over():
                self.trip(Fault.PRESSURE_LIMIT, now)
            elif self.mode != MODE_VALVES:  # pressures, or the on-board controller's
                self.regulate(now)
        self._note_valves(now)
        if _due(now, self.next_tx_us):
            running = self.onboard is not None and self.mode == MODE_CTRL
            if running and self.state == RigState.ARMED:
                self.onboard.step(now)  # type: ignore[union-attr]
            self._send_telemetry(now)
            if self.onboard is not None and self.mode == MODE_CTRL:
                self._send(self.onboard.status())
            self.next_tx_us = (self.next_tx_us + self.cfg.telemetry_period_us) & U32
            if _due(now, self.next_tx_us):
                self.next_tx_us = (now + self.cfg.telemetry_period_us) & U32

    # ---- internals ----------------------------------------------------------------------------
    def _bump_bad(self, n: int) -> None:
        self.rx_bad_frames = (self.rx_bad_frames + n) & 0xFFFF

    def _bad_line(self) -> None:
        self.sensor_bad_lines = (self.sensor_bad_lines + 1) & 0xFFFF

    def fitted(self, i: int) -> bool:
        return bool(self.cfg.chambers_fitted >> i & 1)

    def has_sensor(self, i: int) -> bool:
        return bool(self.cfg.pressure_fitted >> i & 1)

    def link_ok(self, now: int) -> bool:
        return self.have_sample and (
            _elapsed(now, self.last_sample_us) <= self.cfg.link_timeout_ms * 1000
        )

    def _pressure_over(self) -> bool:
        return any(
            self.has_sensor(i) and self.pressures[i] > self.cfg.max_pressure_dapa
            for i in range(codec.N_CHAMBERS)
        )

    def _exhaust_all(self) -> None:
        self.valves = [EXHAUST] * codec.N_CHAMBERS
        self.mode = MODE_VALVES

    def trip(self, fault: int, now: int) -> None:
        self._exhaust_all()
        self.state = RigState.FAULT
        self.faults |= int(fault)
        self._send_telemetry(now)

    def regulate(self, now: int) -> None:
        band, reg = self.cfg.pressure_band_dapa, self.reg
        for i in range(codec.N_CHAMBERS):
            sp, p, h = self.setpoints[i], self.pressures[i], self.history[i]
            if not (self.fitted(i) and self.has_sensor(i)) or sp <= 0:
                if self.valves[i] != h.seen:
                    note_switch(reg, h, self.valves[i], now)
                if h.seen != EXHAUST:
                    note_switch(reg, h, EXHAUST, now)
                self.valves[i] = EXHAUST
            else:
                self.valves[i] = regulate_chamber(reg, h, self.valves[i], sp, p, band, now)

    def _send(self, msg: codec.Message) -> None:
        self._write(codec.encode_frame(msg, self.tx_seq))
        self.tx_seq = (self.tx_seq + 1) & 0xFFFF

    def error(self, code: ErrorCode, mtype: int, seq: int) -> None:
        self._send(codec.Error(int(code), mtype, seq))

    def ack(self, mtype: int, seq: int) -> None:
        self._send(codec.Ack(mtype, seq))

    def _note_valves(self, now: int) -> None:
        """Stamp a change of the applied valve states with the board's clock (v3 telemetry)."""
        if self.valves != self._noted:
            self._noted = list(self.valves)
            self.valves_since_us = now
            self.valve_changes = (self.valve_changes + 1) & 0xFF

    def _send_telemetry(self, now: int) -> None:
        self._note_valves(now)  # a trip's exhaust, the on-board controller's step
        v3 = self.cfg.protocol_version >= 3
        link_ok = self.link_ok(now)
        if self.have_sample:
            age = min(_elapsed(now, self.last_sample_us) // 1000, 0xFFFE)
        else:
            age = codec.AGE_NONE
        pressures = tuple(
            self.pressures[i] if self.has_sensor(i) else codec.PRESSURE_ABSENT
            for i in range(codec.N_CHAMBERS)
        )
        self._send(
            codec.Telemetry(
                board_time_us=now,
                state=int(self.state),
                faults=self.faults | (0 if link_ok else int(Fault.SENSOR_LINK)),
                angle_cdeg=self.angle_cdeg,
                direction_cdeg=self.direction_cdeg,
                sample_age_ms=age,
                sample_count=self.sample_count,
                valves=tuple(self.valves),
                pressures_dapa=pressures,
                last_host_seq=self.last_host_seq,
                rx_bad_frames=self.rx_bad_frames,
                sensor_bad_lines=self.sensor_bad_lines,
                valves_since_us=self.valves_since_us if v3 else None,
                valve_changes=self.valve_changes if v3 else None,
            )
        )

    def _handle(self, mtype: int, seq: int, body: bytes, now: int) -> None:
        self.last_host_seq = seq
        if self.onboard is not None and MsgType.CTRL_PARAMS <= mtype <= MsgType.CTRL_REF:
            if self.onboard.handle(mtype, seq, body, now):
                self.last_cmd_us = now
            return None
        if mtype not in HOST_BODY_LEN:
            return self.error(ErrorCode.UNKNOWN_TYPE, mtype, seq)
        if len(body) != HOST_BODY_LEN[MsgType(mtype)]:
            return self.error(ErrorCode.BAD_LENGTH, mtype, seq)
        if mtype == MsgType.HELLO:
            self._send(self.cfg)
        elif mtype == MsgType.PING:
            self._send(codec.Pong(int.from_bytes(body, "little")))
        elif mtype == MsgType.ARM:
            if not self.link_ok(now):
                return self.error(ErrorCode.SENSOR_LINK_DOWN, mtype, seq)
            if self.angle_cdeg > self.cfg.angle_limit_cdeg or self._pressure_over():
                return self.error(ErrorCode.LIMIT_ACTIVE, mtype, seq)
            self._exhaust_all()
            self.state = RigState.ARMED
            self.faults = 0
            self.ack(mtype, seq)
        elif mtype == MsgType.DISARM:
            self._exhaust_all()
            self.state = RigState.DISARMED
            self.ack(mtype, seq)
        elif mtype == MsgType.EXHAUST_ALL:
            self._exhaust_all()
            self.ack(mtype, seq)
        elif mtype == MsgType.SET_VALVES:
            if any(not INFLATE <= b <= EXHAUST for b in body):
                return self.error(ErrorCode.BAD_VALUE, mtype, seq)
            if self.state != RigState.ARMED:
                return self.error(self.not_armed_code(), mtype, seq)
            self.mode = MODE_VALVES
            for i in range(codec.N_CHAMBERS):
                self.valves[i] = body[i] if self.fitted(i) else EXHAUST
        elif mtype == MsgType.SET_PRESSURES:
            sp = [int.from_bytes(body[2 * i : 2 * i + 2], "little", signed=True) for i in range(6)]
            if any(not 0 <= v <= self.cfg.max_pressure_dapa for v in sp):
                return self.error(ErrorCode.SETPOINT_OUT_OF_RANGE, mtype, seq)
            if self.cfg.pressure_fitted == 0 or any(
                v != 0 and not self.has_sensor(i) for i, v in enumerate(sp)
            ):
                return self.error(ErrorCode.NO_PRESSURE_SENSOR, mtype, seq)
            if self.state != RigState.ARMED:
                return self.error(self.not_armed_code(), mtype, seq)
            self.mode = MODE_PRESSURE
            self.setpoints = sp
            self.regulate(now)
        self.last_cmd_us = now
        return None

    def not_armed_code(self) -> ErrorCode:
        return ErrorCode.FAULT_LATCHED if self.state == RigState.FAULT else ErrorCode.NOT_ARMED
