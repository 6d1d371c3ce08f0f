"""Protocol v3 (and v2, v1) messages <-> payload bytes: type (u8), seq (u16), body, CRC-16.

All integers little-endian. CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over type+seq+body,
appended little-endian. Units on the wire are integers (docs/rig-protocol.md); these dataclasses
carry the wire integers unchanged, ``driver`` converts them to SI.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, fields
from typing import ClassVar

from twin.rig.protocol.framing import frame
from twin.rig.protocol.wire import (  # noqa: F401  (re-exported: codec.MsgType, ...)
    AGE_NONE,
    CAP_PID,
    CAP_REF_STEP,
    CAP_SMC,
    CAP_SMC_OPTIONS,
    CAP_TRACK,
    CTRL_FEED_PRESSURE,
    CTRL_OPPOSITE,
    CTRL_REF_STEP,
    ERROR_TEXT,
    FAULT_TEXT,
    KIND_PID,
    KIND_SMC,
    KIND_TRACK,
    N_CHAMBERS,
    PRESSURE_ABSENT,
    PROTOCOL_VERSION,
    PROTOCOL_VERSIONS,
    REF_SLOTS,
    ErrorCode,
    Fault,
    MsgType,
    RigState,
    describe_faults,
)


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE; crc16(b"123456789") == 0x29B1."""
    return binascii.crc_hqx(data, 0xFFFF)


class CodecError(ValueError):
    """A payload that is not a valid message (CRC, length, type)."""


@dataclass(frozen=True)
class Message:
    TYPE: ClassVar[MsgType]
    FMT: ClassVar[str] = "<"

    def body(self) -> bytes:
        return struct.pack(self.FMT, *self._fields())

    def _fields(self) -> tuple:
        return tuple(getattr(self, f.name) for f in fields(self))

    @classmethod
    def from_body(cls, body: bytes) -> Message:
        if len(body) != struct.calcsize(cls.FMT):
            raise CodecError(
                f"{cls.TYPE.name} body length = {len(body)}; allowed: {struct.calcsize(cls.FMT)}"
            )
        return cls(*struct.unpack(cls.FMT, body))


@dataclass(frozen=True)
class Hello(Message):
    TYPE = MsgType.HELLO
    FMT = "<B"
    protocol_version: int = PROTOCOL_VERSION


@dataclass(frozen=True)
class Ping(Message):
    TYPE = MsgType.PING
    FMT = "<I"
    token: int = 0


@dataclass(frozen=True)
class Arm(Message):
    TYPE = MsgType.ARM


@dataclass(frozen=True)
class Disarm(Message):
    TYPE = MsgType.DISARM


@dataclass(frozen=True)
class ExhaustAll(Message):
    TYPE = MsgType.EXHAUST_ALL


@dataclass(frozen=True)
class SetValves(Message):
    TYPE = MsgType.SET_VALVES
    FMT = "<6B"
    states: tuple[int, ...] = (3,) * N_CHAMBERS

    def _fields(self) -> tuple:
        return tuple(self.states)

    @classmethod
    def from_body(cls, body: bytes) -> Message:
        if len(body) != N_CHAMBERS:
            raise CodecError(f"SET_VALVES body length = {len(body)}; allowed: {N_CHAMBERS}")
        return cls(tuple(body))


@dataclass(frozen=True)
class SetPressures(Message):
    """Setpoints in daPa (10 Pa units), int16."""

    TYPE = MsgType.SET_PRESSURES
    FMT = "<6h"
    setpoints_dapa: tuple[int, ...] = (0,) * N_CHAMBERS

    def _fields(self) -> tuple:
        return tuple(self.setpoints_dapa)

    @classmethod
    def from_body(cls, body: bytes) -> Message:
        if len(body) != 2 * N_CHAMBERS:
            raise CodecError(f"SET_PRESSURES body length = {len(body)}; allowed: {2 * N_CHAMBERS}")
        return cls(struct.unpack(cls.FMT, body))


CAPS_V1_FMT = "<BBBBBBBHHHhhh"


@dataclass(frozen=True)
class Caps(Message):
    """CAPS; v1 is 19 bytes, v2 adds the on-board controller's four bytes (23)."""

    TYPE = MsgType.CAPS
    FMT = CAPS_V1_FMT + "BBBB"
    protocol_version: int = 1  # the default describes a v1 board; see ``caps_v2``
    fw_major: int = 0
    fw_minor: int = 1
    fw_patch: int = 0
    n_chambers: int = N_CHAMBERS
    chambers_fitted: int = 0x3F  # bit i: chamber i has a valve
    pressure_fitted: int = 0x00  # bit i: chamber i has a pressure sensor
    telemetry_period_us: int = 20000
    watchdog_ms: int = 100
    link_timeout_ms: int = 200
    angle_limit_cdeg: int = 7000  # the paper's bends reach ~40 deg, inflation overshoots to ~55
    max_pressure_dapa: int = 6000
    pressure_band_dapa: int = 200  # the firmware's default (firmware/README.md, regulator)
    capabilities: int = 0  # v2: CAP_SMC | CAP_PID | CAP_SMC_OPTIONS | CAP_TRACK | CAP_REF_STEP
    ctrl_image_max: int = 0  # v2: bytes of parameter image the board holds
    ctrl_max_order: int = 0  # v2: largest ARX order n, m
    ctrl_max_delay: int = 0  # v2: largest input delay [periods]

    def body(self) -> bytes:
        v = self._fields()
        if self.protocol_version < 2:
            return struct.pack(CAPS_V1_FMT, *v[:13])
        return struct.pack(self.FMT, *v)

    @classmethod
    def from_body(cls, body: bytes) -> Message:
        n1, n2 = struct.calcsize(CAPS_V1_FMT), struct.calcsize(cls.FMT)
        if len(body) == n1:
            return cls(*struct.unpack(CAPS_V1_FMT, body))
        if len(body) == n2:
            return cls(*struct.unpack(cls.FMT, body))
        raise CodecError(f"CAPS body length = {len(body)}; allowed: {n1} (v1) or {n2} (v2)")


def caps_v2(**kw: int) -> Caps:
    """CAPS of a v2 board with the controller on board (``protocol_version=3``: a v3 board,
    as firmware rig_core.h sends it; ``caps_v3``)."""
    caps = CAP_SMC | CAP_PID | CAP_SMC_OPTIONS | CAP_TRACK | CAP_REF_STEP
    base = {"protocol_version": 2, "fw_minor": 2, "capabilities": caps, "ctrl_image_max": 140,
            "ctrl_max_order": 8, "ctrl_max_delay": 5}  # fmt: skip
    return Caps(**{**base, **kw})


def caps_v3(**kw: int) -> Caps:
    """CAPS of a v3 board: v2's, telemetry with the valve states' apply time."""
    return caps_v2(**{"protocol_version": 3, **kw})


@dataclass(frozen=True)
class Pong(Message):
    TYPE = MsgType.PONG
    FMT = "<I"
    token: int = 0


@dataclass(frozen=True)
class Ack(Message):
    TYPE = MsgType.ACK
    FMT = "<BH"
    acked_type: int = 0
    acked_seq: int = 0


@dataclass(frozen=True)
class Error(Message):
    TYPE = MsgType.ERROR
    FMT = "<BBH"
    code: int = 0
    offending_type: int = 0
    offending_seq: int = 0


TELEMETRY_FMT = "<IBHhhHH6B6hHHH"
TELEMETRY_V3_FMT = TELEMETRY_FMT + "IB"  # v3: when the valve states last changed, and how often


@dataclass(frozen=True)
class Telemetry(Message):
    """TELEMETRY: 39 bytes (v1, v2); v3 appends ``valves_since_us`` and ``valve_changes`` (44).
    Both None: a v1/v2 frame."""

    TYPE = MsgType.TELEMETRY
    FMT = TELEMETRY_FMT
    board_time_us: int = 0  # u32, wraps after 71.6 min
    state: int = 0  # RigState
    faults: int = 0  # Fault bits
    angle_cdeg: int = 0  # bending angle, 0.01 deg
    direction_cdeg: int = 0  # azimuth, 0.01 deg, -18000..17999
    sample_age_ms: int = AGE_NONE  # since the last orientation sample arrived
    sample_count: int = 0  # orientation samples received (wraps)
    valves: tuple[int, ...] = (3,) * N_CHAMBERS  # applied ValveState per chamber
    pressures_dapa: tuple[int, ...] = (PRESSURE_ABSENT,) * N_CHAMBERS  # 10 Pa units
    last_host_seq: int = 0  # seq of the last valid host frame
    rx_bad_frames: int = 0  # host frames dropped by the board (COBS/CRC/length)
    sensor_bad_lines: int = 0  # sensor lines dropped by the board
    valves_since_us: int | None = None  # v3: board time at which ``valves`` last changed
    valve_changes: int | None = None  # v3: changes of ``valves`` so far (u8, wraps)

    def _fields(self) -> tuple:
        v3 = () if self.valves_since_us is None else (self.valves_since_us, self.valve_changes)
        return (
            self.board_time_us,
            self.state,
            self.faults,
            self.angle_cdeg,
            self.direction_cdeg,
            self.sample_age_ms,
            self.sample_count,
            *self.valves,
            *self.pressures_dapa,
            self.last_host_seq,
            self.rx_bad_frames,
            self.sensor_bad_lines,
            *v3,
        )

    def body(self) -> bytes:
        fmt = TELEMETRY_FMT if self.valves_since_us is None else TELEMETRY_V3_FMT
        return struct.pack(fmt, *self._fields())

    @classmethod
    def from_body(cls, body: bytes) -> Message:
        n2, n3 = struct.calcsize(TELEMETRY_FMT), struct.calcsize(TELEMETRY_V3_FMT)
        if len(body) not in (n2, n3):
            raise CodecError(
                f"TELEMETRY body length = {len(body)}; allowed: {n2} (v1, v2) or {n3} (v3)"
            )
        v = struct.unpack(TELEMETRY_FMT if len(body) == n2 else TELEMETRY_V3_FMT, body)
        return cls(*v[:7], tuple(v[7:13]), tuple(v[13:19]), *v[19:])


@dataclass(frozen=True)
class CtrlParams(Message):
    """Bytes of the controller parameter image at ``offset`` (1..58 bytes)."""

    TYPE = MsgType.CTRL_PARAMS
    offset: int = 0
    data: bytes = b""

    def body(self) -> bytes:
        return bytes([self.offset]) + bytes(self.data)

    @classmethod
    def from_body(cls, body: bytes) -> Message:
        if not 2 <= len(body) <= 59:
            raise CodecError(f"CTRL_PARAMS body length = {len(body)}; allowed: 2..59")
        return cls(body[0], bytes(body[1:]))


@dataclass(frozen=True)
class CtrlStart(Message):
    TYPE = MsgType.CTRL_START
    FMT = "<BBBBHHff"
    kind: int = KIND_SMC
    chamber: int = 0  # released chamber 0..5
    flags: int = 0  # CTRL_OPPOSITE | CTRL_FEED_PRESSURE
    reserved: int = 0
    image_len: int = 0
    image_crc: int = 0
    u0_pa: float = 0.0  # input held before the start [Pa]
    theta_ref_rad: float = 0.0  # reference at and before the first step [rad]


@dataclass(frozen=True)
class CtrlRef(Message):
    """The reference of a board step (4 bytes: SMC, PID); the tracking SMC (KIND_TRACK) adds
    its feedforward [Pa] and target [rad] (12 bytes), computed by the host. ``step`` (a session
    started with CTRL_REF_STEP): the board step that uses them (1 = the first), sent first as a
    u32 (8 / 16 bytes); without it the values are for the board's next step."""

    TYPE = MsgType.CTRL_REF
    FMT = "<f"
    theta_ref_rad: float = 0.0  # theta_ref(k+1) [rad]
    u_ff_pa: float | None = None  # KIND_TRACK: feedforward of the step [Pa]
    target_rad: float | None = None  # KIND_TRACK: target of the step [rad]
    step: int | None = None  # CTRL_REF_STEP: the board step these are for

    def body(self) -> bytes:
        head = b"" if self.step is None else struct.pack("<I", self.step)
        if self.u_ff_pa is None or self.target_rad is None:
            return head + struct.pack("<f", self.theta_ref_rad)
        return head + struct.pack("<3f", self.theta_ref_rad, self.u_ff_pa, self.target_rad)

    @classmethod
    def from_body(cls, body: bytes) -> Message:
        n = len(body)
        if n in (4, 12):
            return cls(*struct.unpack(f"<{n // 4}f", body))
        if n in (8, 16):
            v = struct.unpack(f"<{n // 4 - 1}f", body[4:])
            return cls(*v, step=struct.unpack_from("<I", body)[0])  # type: ignore[misc]
        raise CodecError(f"CTRL_REF body length = {n}; allowed: 4, 8, 12 or 16")


@dataclass(frozen=True)
class CtrlStatus(Message):
    """The on-board controller's step, sent after each TELEMETRY while it runs (SI floats);
    with CTRL_REF_STEP 34 bytes: ``ref_step``, the step of the CTRL_REF values it used."""

    TYPE = MsgType.CTRL_STATUS
    FMT = "<I6fH"
    steps: int = 0  # steps since CTRL_START (1 at the first)
    theta_rad: float = 0.0  # measured angle the step used [rad]
    theta_ref_rad: float = 0.0  # theta_ref(k+1) it used [rad]
    u_cmd_pa: float = 0.0  # SMC: before clipping; PID: gain x sigma [Pa]
    u_pa: float = 0.0  # the command [Pa]
    s: float = 0.0  # SMC: s(k-1) [rad-based]; PID: sigma [rad/s]
    aux: float = 0.0  # SMC: d_hat [rad]; PID: integral [rad s]
    step_us: int = 0  # duration of the step on the board [us]
    ref_step: int | None = None  # CTRL_REF_STEP: step of the CTRL_REF used (0: CTRL_START's)

    def body(self) -> bytes:
        v = struct.pack(self.FMT, *self._fields()[:8])
        return v if self.ref_step is None else v + struct.pack("<I", self.ref_step)

    @classmethod
    def from_body(cls, body: bytes) -> Message:
        n = struct.calcsize(cls.FMT)
        if len(body) == n:
            return cls(*struct.unpack(cls.FMT, body))
        if len(body) == n + 4:
            return cls(*struct.unpack(cls.FMT + "I", body))
        raise CodecError(f"CTRL_STATUS body length = {len(body)}; allowed: {n} or {n + 4}")


MESSAGES: dict[int, type[Message]] = {
    m.TYPE: m
    for m in (
        Hello, Ping, Arm, Disarm, SetValves, SetPressures, ExhaustAll,
        Caps, Pong, Ack, Telemetry, Error, CtrlParams, CtrlStart, CtrlRef, CtrlStatus,
    )
}  # fmt: skip


def encode(msg: Message, seq: int) -> bytes:
    """Payload (type, seq, body, CRC) of ``msg``; not yet COBS-encoded."""
    head = struct.pack("<BH", msg.TYPE, seq & 0xFFFF) + msg.body()
    return head + struct.pack("<H", crc16(head))


def encode_frame(msg: Message, seq: int) -> bytes:
    """The bytes to write: ``00 COBS(payload) 00``."""
    return frame(encode(msg, seq))


def check(payload: bytes) -> tuple[int, int, bytes]:
    """(type, seq, body) of a payload whose CRC is right; raises :class:`CodecError`."""
    if len(payload) < 5:
        raise CodecError(f"payload length = {len(payload)}; allowed: >= 5")
    head, crc = payload[:-2], struct.unpack("<H", payload[-2:])[0]
    if crc16(head) != crc:
        raise CodecError(f"CRC = 0x{crc:04X}; computed 0x{crc16(head):04X}")
    return head[0], head[1] | head[2] << 8, head[3:]


def decode(payload: bytes) -> tuple[int, Message]:
    """(seq, message) of a payload; raises :class:`CodecError` (CRC, type, length)."""
    mtype, seq, body = check(payload)
    cls = MESSAGES.get(mtype)
    if cls is None:
        raise CodecError(f"message type = 0x{mtype:02X}; unknown")
    return seq, cls.from_body(body)
