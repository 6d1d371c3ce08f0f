"""Host driver for the rig firmware: handshake, arming, commands, telemetry in SI units.

Wire integers (0.01 deg, 10 Pa, us, ms) become rad, Pa and s here and nowhere else.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from twin.rig import RigError
from twin.rig.host.transport import SerialLink
from twin.rig.protocol import codec
from twin.rig.protocol.codec import ERROR_TEXT, ErrorCode, MsgType

CDEG2RAD = math.pi / 18000.0
DAPA2PA = 10.0


@dataclass(frozen=True)
class RigInfo:
    """What the board reported in CAPS, in SI."""

    port: str
    protocol_version: int
    firmware_version: str
    n_chambers: int
    chambers_fitted: int  # bit mask
    pressure_fitted: int  # bit mask
    telemetry_period_s: float
    watchdog_s: float
    link_timeout_s: float
    angle_limit_rad: float
    max_pressure_pa: float
    pressure_band_pa: float
    capabilities: int = 0  # v2: codec.CAP_SMC | codec.CAP_PID (0 on a v1 board)
    ctrl_image_max: int = 0  # v2: parameter image bytes the board holds

    @property
    def has_pressure_sensors(self) -> bool:
        return self.pressure_fitted != 0

    def runs_on_board(self, kind: int) -> bool:
        """True when the board can run controller ``kind`` (codec.KIND_SMC / PID / TRACK)."""
        bits = {codec.KIND_SMC: codec.CAP_SMC, codec.KIND_TRACK: codec.CAP_TRACK}
        bit = bits.get(kind, codec.CAP_PID)
        return self.protocol_version >= 2 and bool(self.capabilities & bit)


@dataclass(frozen=True)
class RigSample:
    """One telemetry frame in SI; ``received_s`` is the host's perf_counter at arrival."""

    seq: int
    received_s: float
    board_time_s: float  # unwrapped board clock [s]
    state: int
    faults: int
    angle_rad: float
    direction_rad: float
    sample_age_s: float  # NaN: no sensor sample yet
    sample_count: int
    valves: tuple[int, ...]
    pressure_pa: np.ndarray  # (6,), NaN where no sensor
    last_host_seq: int
    rx_bad_frames: int
    sensor_bad_lines: int
    valves_since_s: float = math.nan  # v3: when ``valves`` last changed, board clock [s]
    valve_changes: float = math.nan  # v3: the board's count of valve changes (mod 256)


def age_s(sample_age_ms: int) -> float:
    """The sample age [s] from the board's whole milliseconds: the board floors its count
    (``rig_core.cpp``), so the true age lies in [ms, ms + 1) and its centre is unbiased."""
    return (sample_age_ms + 0.5) * 1e-3


def sample_from_telemetry(
    t: codec.Telemetry, seq: int, received_s: float, board_s: float
) -> RigSample:
    p = np.array([np.nan if v == codec.PRESSURE_ABSENT else v * DAPA2PA for v in t.pressures_dapa])
    return RigSample(
        seq=seq,
        received_s=received_s,
        board_time_s=board_s,
        state=t.state,
        faults=t.faults,
        angle_rad=t.angle_cdeg * CDEG2RAD,
        direction_rad=t.direction_cdeg * CDEG2RAD,
        sample_age_s=math.nan if t.sample_age_ms == codec.AGE_NONE else age_s(t.sample_age_ms),
        sample_count=t.sample_count,
        valves=tuple(t.valves),
        pressure_pa=p,
        last_host_seq=t.last_host_seq,
        rx_bad_frames=t.rx_bad_frames,
        sensor_bad_lines=t.sensor_bad_lines,
        valves_since_s=math.nan
        if t.valves_since_us is None
        else board_s - ((t.board_time_us - t.valves_since_us) & 0xFFFFFFFF) * 1e-6,
        valve_changes=math.nan if t.valve_changes is None else float(t.valve_changes),
    )


class RigDriver:
    """Talks protocol v1 or v2 to one board; thread-safe for one controlling thread + the reader."""

    def __init__(self, port: str, baudrate: int = 115200, ack_timeout_s: float = 0.3) -> None:
        self.port = port
        self.ack_timeout_s = ack_timeout_s
        self.info: RigInfo | None = None
        self.lost_frames = 0  # gaps in the board's sequence numbers
        self.codec_bad = 0  # payloads with a bad CRC, type or length
        self.telemetry_count = 0
        self.status_count = 0  # CTRL_STATUS frames (v2, controller on board)
        self._status: tuple[int, codec.CtrlStatus] | None = None  # (board seq, newest status)
        self._statuses: list[tuple[int, codec.CtrlStatus, np.ndarray | None]] = []
        self._cond = threading.Condition()
        self._tx_seq = 0
        self._rx_seq: int | None = None
        self._latest: RigSample | None = None
        self._replies: dict[int, codec.Message] = {}  # host seq -> ACK/ERROR
        self._async_errors: list[codec.Error] = []
        self._pongs: dict[int, float] = {}
        self._caps: codec.Caps | None = None
        self._caps_seq = 0
        self._lost_at_caps = 0
        self._bad_baseline = 0
        self._lost: str | None = None
        self._board_last_us: int | None = None
        self._board_us = 0
        self._link = SerialLink(port, self._on_payload, self._on_lost, baudrate)

    # ---- reader thread -------------------------------------------------------------------------
    def _on_payload(self, payload: bytes) -> None:
        now = time.perf_counter()
        try:
            seq, msg = codec.decode(payload)
        except codec.CodecError:
            self.codec_bad += 1
            return
        with self._cond:
            if self._rx_seq is not None:
                gap = (seq - self._rx_seq - 1) & 0xFFFF
                if gap < 0x8000:
                    self.lost_frames += gap
            self._rx_seq = seq
            if isinstance(msg, codec.Telemetry):
                if self._board_last_us is not None:
                    self._board_us += (msg.board_time_us - self._board_last_us) & 0xFFFFFFFF
                self._board_last_us = msg.board_time_us
                self._latest = sample_from_telemetry(msg, seq, now, self._board_us * 1e-6)
                self.telemetry_count += 1
            elif isinstance(msg, codec.CtrlStatus):
                self._status = (seq, msg)
                self.status_count += 1
                t = self._latest  # the TELEMETRY frame of the same tick precedes it
                same = t is not None and t.seq == (seq - 1) & 0xFFFF
                self._statuses.append((seq, msg, t.pressure_pa if same else None))
            elif isinstance(msg, codec.Caps):
                self._caps = msg
                self._caps_seq = seq
                self._lost_at_caps = self.lost_frames  # boot chatter before CAPS is not lost
            elif isinstance(msg, codec.Pong):
                self._pongs[msg.token] = now
            elif isinstance(msg, codec.Ack):
                self._replies[msg.acked_seq] = msg
            elif isinstance(msg, codec.Error):
                self._replies[msg.offending_seq] = msg
                if msg.offending_type in (MsgType.SET_VALVES, MsgType.SET_PRESSURES,
                                          MsgType.CTRL_REF):  # fmt: skip
                    self._async_errors.append(msg)
            self._cond.notify_all()

    def _on_lost(self, exc: BaseException | None) -> None:
        with self._cond:
            if self._lost is None:
                why = str(exc).splitlines()[0] if exc else "port closed"
                if "returned no data" in why:  # pyserial's wording for a vanished device
                    why = "device disconnected or cable pulled"
                self._lost = f"rig at {self.port}: connection lost ({why})"
            self._cond.notify_all()

    # ---- helpers -------------------------------------------------------------------------------
    def reader_thread_ids(self) -> list[int]:
        """Native ids of the threads that read the port (to run at the host's priority)."""
        tid = self._link.reader_thread_id
        return [] if tid is None else [tid]

    @property
    def bad_frames(self) -> int:
        """Frames from the board dropped on this host (COBS + CRC/type/length)."""
        return self._link.deframer.stats.bad_frames + self.codec_bad - self._bad_baseline

    def check_link(self) -> None:
        """Raise :class:`RigError` if the connection was lost or the board refused a command."""
        if self._lost:
            raise RigError(self._lost)
        if self._async_errors:
            e = self._async_errors.pop(0)
            raise RigError(self._error_text(e))

    def _error_text(self, e: codec.Error) -> str:
        try:
            what = ERROR_TEXT[ErrorCode(e.code)]
            name = ErrorCode(e.code).name
        except ValueError:
            what, name = "unknown error", str(e.code)
        try:
            mtype = MsgType(e.offending_type).name
        except ValueError:
            mtype = f"0x{e.offending_type:02X}"
        return f"rig at {self.port} refused {mtype}: {what} (error {name})"

    def send(self, msg: codec.Message, *, check: bool = True) -> int:
        """Send ``msg``; returns its sequence number. ``check``: raise a queued refusal first."""
        if check:
            self.check_link()
        elif self._lost:
            raise RigError(self._lost)
        with self._cond:
            seq = self._tx_seq
            self._tx_seq = (self._tx_seq + 1) & 0xFFFF
        self._link.write(codec.encode_frame(msg, seq))
        return seq

    def request(
        self, msg: codec.Message, timeout_s: float | None = None, *, tries: int = 1,
        check: bool = True,
    ) -> codec.Message:  # fmt: skip
        """Send ``msg`` and wait for its ACK, resending up to ``tries`` times in all when no
        reply comes (a frame or its reply corrupted or lost on the wire): only for idempotent
        messages (ARM before the first command, DISARM, EXHAUST_ALL, HELLO, PING). Raises
        :class:`RigError` on ERROR, a lost link, or no reply to any try. ``check = False``:
        queued refusals of earlier commands are not raised (the end-of-run sequence)."""
        wait = timeout_s or self.ack_timeout_s
        for _ in range(max(1, tries)):
            seq = self.send(msg, check=check)
            deadline = time.perf_counter() + wait
            with self._cond:
                while seq not in self._replies:
                    left = deadline - time.perf_counter()
                    if self._lost or left <= 0:
                        break
                    self._cond.wait(left)
                reply = self._replies.pop(seq, None)
            if self._lost:
                raise RigError(self._lost)
            if check:
                self.check_link()
            if isinstance(reply, codec.Error):
                raise RigError(self._error_text(reply))
            if reply is not None:
                return reply
        raise RigError(f"rig at {self.port}: no reply to {msg.TYPE.name} within {wait:.2f} s"
                       f" ({max(1, tries)} tries)")  # fmt: skip

    def drain_refusals(self) -> list[str]:
        """Forget queued refusals of earlier commands; returns their texts (for the log)."""
        with self._cond:
            errs, self._async_errors = self._async_errors, []
        return [self._error_text(e) for e in errs]

    # ---- public API ----------------------------------------------------------------------------
    def handshake(self, timeout_s: float = 4.0, retry_s: float = 0.1) -> RigInfo:
        """HELLO until CAPS arrives (opening the port resets a Mega: ~1-2 s of bootloader).

        Boot chatter and stale bytes need no flush: the 0x00 delimiters resynchronise, and the
        counters start from the CAPS frame. (tcflush would race the reader thread: pyserial then
        reads zero bytes and reports a disconnect.)
        """
        deadline = time.perf_counter() + timeout_s
        with self._cond:
            self._caps = None
        while True:
            self.send(codec.Hello(codec.PROTOCOL_VERSION))
            until = min(deadline, time.perf_counter() + retry_s)
            with self._cond:
                while self._caps is None and not self._lost:
                    left = until - time.perf_counter()
                    if left <= 0:
                        break
                    self._cond.wait(left)
                caps = self._caps
            self.check_link()
            if caps is not None:
                break
            if time.perf_counter() >= deadline:
                raise RigError(
                    f"rig at {self.port}: no answer to HELLO within {timeout_s:.1f} s"
                    " (wrong port, wrong baud rate or firmware not flashed?)"
                )
        with self._cond:
            # count from CAPS on; frames after it (telemetry may follow at once) stay counted
            self.lost_frames -= self._lost_at_caps
            self._lost_at_caps = 0
            self._bad_baseline = self._link.deframer.stats.bad_frames + self.codec_bad
        if caps.protocol_version not in codec.PROTOCOL_VERSIONS:
            raise RigError(
                f"rig at {self.port} speaks protocol version {caps.protocol_version}; this host"
                f" speaks versions {', '.join(map(str, codec.PROTOCOL_VERSIONS))} (update the"
                " firmware or the host)"
            )
        self.info = RigInfo(
            port=self.port,
            protocol_version=caps.protocol_version,
            firmware_version=f"{caps.fw_major}.{caps.fw_minor}.{caps.fw_patch}",
            n_chambers=caps.n_chambers,
            chambers_fitted=caps.chambers_fitted,
            pressure_fitted=caps.pressure_fitted,
            telemetry_period_s=caps.telemetry_period_us * 1e-6,
            watchdog_s=caps.watchdog_ms * 1e-3,
            link_timeout_s=caps.link_timeout_ms * 1e-3,
            angle_limit_rad=caps.angle_limit_cdeg * CDEG2RAD,
            max_pressure_pa=caps.max_pressure_dapa * DAPA2PA,
            pressure_band_pa=caps.pressure_band_dapa * DAPA2PA,
            capabilities=caps.capabilities if caps.protocol_version >= 2 else 0,
            ctrl_image_max=caps.ctrl_image_max if caps.protocol_version >= 2 else 0,
        )
        return self.info

    def arm(self, tries: int = 1) -> None:
        """ARM; a resend of an ARM the board already applied is harmless before the first
        command (the firmware re-arms: all exhausted, latches cleared, ACK again)."""
        self.request(codec.Arm(), tries=tries)

    def disarm(self, tries: int = 1, check: bool = True) -> None:
        self.request(codec.Disarm(), tries=tries, check=check)

    def exhaust_all(self, tries: int = 1, check: bool = True) -> None:
        self.request(codec.ExhaustAll(), tries=tries, check=check)

    def end_run(self, tries: int = 5) -> dict[str, object]:
        """The end of every run: EXHAUST_ALL then DISARM, each confirmed by its ACK.

        Refusals still queued from the run (e.g. FAULT_LATCHED after a stall) are drained and
        reported, not raised; each message is resent up to ``tries`` times. Returns what
        happened; raises :class:`RigError` (one line) if either was not confirmed.
        """
        done: dict[str, object] = {"refusals_drained": self.drain_refusals()}
        errors = []
        for name, fn in (("exhaust_all", self.exhaust_all), ("disarm", self.disarm)):
            try:
                fn(tries=tries, check=False)
                done[name] = "confirmed"
            except RigError as exc:
                done[name] = str(exc)
                errors.append(str(exc))
                if self._lost:
                    break
        done["refusals_drained"] = [*done["refusals_drained"], *self.drain_refusals()]  # type: ignore[misc]
        if errors:
            raise RigError(
                f"{errors[0]}: end of run not confirmed; the board's watchdog exhausts all"
                " valves when commands stop"
            )
        return done

    def set_valves(self, states: list[int] | tuple[int, ...] | np.ndarray) -> int:
        """Valve state per chamber (1 inflate, 2 hold, 3 exhaust); returns the frame's seq."""
        return self.send(codec.SetValves(tuple(int(s) for s in states)))

    def set_pressures(self, setpoints_pa: list[float] | np.ndarray) -> int:
        """Gauge pressure setpoint per chamber [Pa]; the board regulates with its valves."""
        if self.info is not None:
            hi = self.info.max_pressure_pa
            for i, p in enumerate(setpoints_pa):
                if not 0.0 <= p <= hi:
                    raise ValueError(f"pressure setpoint[{i}] = {p} Pa; allowed: 0..{hi:g} Pa")
        return self.send(codec.SetPressures(tuple(round(p / DAPA2PA) for p in setpoints_pa)))

    def ping(self, timeout_s: float = 0.5) -> float:
        """Round trip of a PING [s]."""
        token = int(time.perf_counter_ns() & 0xFFFFFFFF)
        t0 = time.perf_counter()
        self.send(codec.Ping(token))
        with self._cond:
            while token not in self._pongs and not self._lost:
                left = t0 + timeout_s - time.perf_counter()
                if left <= 0:
                    break
                self._cond.wait(left)
            t1 = self._pongs.pop(token, None)
        self.check_link()
        if t1 is None:
            raise RigError(f"rig at {self.port}: no PONG within {timeout_s:.2f} s")
        return t1 - t0

    def latest_status(self) -> tuple[int, codec.CtrlStatus] | None:
        """(its board sequence number, the newest CTRL_STATUS) or None."""
        with self._cond:
            return self._status

    def drain_statuses(self) -> list[tuple[int, codec.CtrlStatus, np.ndarray | None]]:
        """Every CTRL_STATUS since the last call: (seq, status, pressures [Pa] of its tick)."""
        with self._cond:
            out, self._statuses = self._statuses, []
        return out

    def latest(self) -> RigSample | None:
        with self._cond:
            return self._latest

    def wait_telemetry(self, newer_than: int, timeout_s: float) -> RigSample | None:
        """Wait until more than ``newer_than`` telemetry frames arrived; the newest or None."""
        deadline = time.perf_counter() + timeout_s
        with self._cond:
            while self.telemetry_count <= newer_than and not self._lost:
                left = deadline - time.perf_counter()
                if left <= 0:
                    break
                self._cond.wait(left)
            ok = self.telemetry_count > newer_than
            latest = self._latest
        self.check_link()
        return latest if ok else None

    def close(self) -> None:
        self._link.close()


def connect(port: str, baudrate: int = 115200, handshake_timeout_s: float = 4.0) -> RigDriver:
    """Open ``port`` and handshake; closes the port again if the handshake fails."""
    drv = RigDriver(port, baudrate)
    try:
        drv.handshake(handshake_timeout_s)
    except BaseException:
        drv.close()
        raise
    return drv
