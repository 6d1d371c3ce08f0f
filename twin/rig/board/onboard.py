"""Protocol v2 of the virtual rig: the controller on the board, mirroring ``rig_onboard.cpp``.

``OnBoard`` is the ``V2Part`` the emulator injects into ``twin.rig.board.core.RigCore`` when the
board announces protocol v2 (``RigCore(..., v2=OnBoard)``); it reaches the core through the
core's public methods only (``ack``, ``error``, ``trip``, ``regulate``, ...). The
order of the checks, the float32 signed angle (``cosf``), the setpoint rounding and the
CTRL_STATUS fields follow ``firmware/softtwin_rig/rig_onboard.cpp`` statement by statement, and
the command comes from the firmware's own ``controller.c``
(``twin.rig.board.c_controller.CController``).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import struct

from twin.rig import RigError
from twin.rig.board.c_controller import CController
from twin.rig.board.core import MODE_CTRL, RigCore
from twin.rig.protocol import codec
from twin.rig.protocol.codec import (
    CTRL_FEED_PRESSURE,
    CTRL_OPPOSITE,
    CTRL_REF_STEP,
    KIND_PID,
    KIND_SMC,
    KIND_TRACK,
    REF_SLOTS,
    ErrorCode,
)
from twin.rig.protocol.codec import MsgType as T

IMAGE_MAX = 140
SMC_LENGTHS = (140, 132)  # the full SMC image, the one of firmware 0.1 (options read as 0)
IMAGE_LENGTHS = {KIND_PID: (36,), KIND_TRACK: (36,), KIND_SMC: SMC_LENGTHS}
_LIBM = ctypes.CDLL(ctypes.util.find_library("m") or None)
_LIBM.cosf.argtypes = [ctypes.c_float]
_LIBM.cosf.restype = ctypes.c_float


def f32(x: float) -> float:
    """``x`` rounded to float32."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


PI = f32(3.14159265358979)
CDEG2RAD = f32(PI / 18000.0)  # as the firmware's float constants: pi in float32, then divided
SPACING = f32(PI / 3.0)
TENTH = f32(0.1)


class OnBoard:
    """CTRL_PARAMS / CTRL_START / CTRL_REF and the per-tick step of the on-board controller."""

    def __init__(self, core: RigCore) -> None:
        self.core = core
        self.image = bytearray(IMAGE_MAX)
        self.ctrl = None
        self.kind = 0
        self.chamber = 0
        self.flags = 0
        self.ref_next = 0.0
        self.refs: list[tuple[int, float, float, float]] = [(0, 0.0, 0.0, 0.0)] * REF_SLOTS
        self.ref_step = 0  # the step whose CTRL_REF values are in force (0: CTRL_START's)
        self.theta = 0.0
        self.p_prev = 0.0
        self.have_p_prev = False
        self.steps = 0
        self.limit = 0.0

    # ---- measurements as the board computes them (float32) ----------------------------------
    def signed_angle_rad(self) -> float:
        c = self.core
        away = f32(f32(self.chamber * SPACING) + PI)
        arg = f32(f32(c.direction_cdeg * CDEG2RAD) - away)
        return f32(f32(c.angle_cdeg * CDEG2RAD) * _LIBM.cosf(arg))

    def signed_pressure_pa(self) -> float:
        c = self.core
        p = f32(c.pressures[self.chamber] * 10.0)
        if self.flags & CTRL_OPPOSITE:
            p = f32(p - c.pressures[(self.chamber + 3) % 6] * 10.0)
        return p

    # ---- messages ------------------------------------------------------------------------------
    def handle(self, mtype: int, seq: int, body: bytes, now: int) -> bool:
        """True when accepted (the caller feeds the watchdog)."""
        c = self.core
        if mtype == T.CTRL_PARAMS:
            if len(body) < 2:
                return self._no(ErrorCode.BAD_LENGTH, mtype, seq)
            off = body[0]
            if off + len(body) - 1 > IMAGE_MAX:
                return self._no(ErrorCode.BAD_VALUE, mtype, seq)
            if c.mode == MODE_CTRL:
                return self._no(ErrorCode.CTRL_ACTIVE, mtype, seq)
            self.image[off : off + len(body) - 1] = body[1:]
            c.ack(mtype, seq)
            return True
        if mtype == T.CTRL_START:
            if len(body) != 16:
                return self._no(ErrorCode.BAD_LENGTH, mtype, seq)
            return self._start(seq, codec.CtrlStart.from_body(body), now)  # type: ignore[arg-type]
        if len(body) not in (4, 8, 12, 16):
            return self._no(ErrorCode.BAD_LENGTH, mtype, seq)
        if c.state != codec.RigState.ARMED:
            return self._no(c.not_armed_code(), mtype, seq)
        if c.mode != MODE_CTRL or self.ctrl is None:
            return self._no(ErrorCode.CTRL_NOT_RUNNING, mtype, seq)
        track = self.kind == KIND_TRACK
        indexed = bool(self.flags & CTRL_REF_STEP)
        if len(body) != (12 if track else 4) + (4 if indexed else 0):
            return self._no(ErrorCode.BAD_LENGTH, mtype, seq)
        step = struct.unpack_from("<I", body)[0] if indexed else self.steps + 1
        v = body[4:] if indexed else body
        ref = struct.unpack_from("<f", v)[0]
        u_ff, target = struct.unpack_from("<2f", v, 4) if track else (0.0, 0.0)
        lim = self.limit
        if (
            not -lim <= ref <= lim
            or (track and not (math.isfinite(u_ff) and -lim <= target <= lim))
            or step == 0 or step > self.steps + REF_SLOTS
        ):  # fmt: skip
            return self._no(ErrorCode.BAD_VALUE, mtype, seq)
        if step > self.steps:  # else its step has run: too late, but the watchdog is fed
            self.refs[step % REF_SLOTS] = (step, ref, u_ff, target)
        return True

    def _no(self, code: ErrorCode, mtype: int, seq: int) -> bool:
        self.core.error(code, mtype, seq)
        return False

    def _start(self, seq: int, m: codec.CtrlStart, now: int) -> bool:
        c, t = self.core, T.CTRL_START
        if (
            m.kind not in (KIND_SMC, KIND_PID, KIND_TRACK) or m.chamber >= 6
            or m.flags & ~(CTRL_OPPOSITE | CTRL_FEED_PRESSURE | CTRL_REF_STEP) or m.reserved != 0
            or not math.isfinite(m.u0_pa) or not math.isfinite(m.theta_ref_rad)
        ):  # fmt: skip
            return self._no(ErrorCode.BAD_VALUE, t, seq)
        ok = m.image_len in IMAGE_LENGTHS[m.kind]
        image = bytes(self.image[: m.image_len])
        if not ok or codec.crc16(image) != m.image_crc:
            return self._no(ErrorCode.CTRL_PARAMS_INVALID, t, seq)
        try:
            trial = CController(m.kind, image)
        except RigError:  # no compiler here: the virtual board cannot run the controller
            return self._no(ErrorCode.CTRL_PARAMS_INVALID, t, seq)
        dt, lo, hi, limit = struct.unpack_from("<4f", image)
        period = c.cfg.telemetry_period_us
        bad = trial.init_code or not period - 0.5 <= f32(dt * f32(1e6)) <= period + 0.5
        if bad or not -limit <= m.theta_ref_rad <= limit:
            return self._no(ErrorCode.CTRL_PARAMS_INVALID, t, seq)
        pmax = c.cfg.max_pressure_dapa * 10.0
        if hi > pmax or lo < -pmax or (lo < 0.0 and not m.flags & CTRL_OPPOSITE):
            return self._no(ErrorCode.SETPOINT_OUT_OF_RANGE, t, seq)
        opp = (m.chamber + 3) % 6
        if not (c.fitted(m.chamber) and c.has_sensor(m.chamber)) or (
            m.flags & CTRL_OPPOSITE and not (c.fitted(opp) and c.has_sensor(opp))
        ):
            return self._no(ErrorCode.NO_PRESSURE_SENSOR, t, seq)
        if c.state != codec.RigState.ARMED:
            return self._no(c.not_armed_code(), t, seq)
        if not c.link_ok(now):
            return self._no(ErrorCode.SENSOR_LINK_DOWN, t, seq)
        self.kind, self.chamber, self.flags, self.limit = m.kind, m.chamber, m.flags, limit
        theta0 = self.signed_angle_rad()
        trial.reset(theta0, m.u0_pa, m.theta_ref_rad)
        self.ctrl = trial
        self.ref_next = m.theta_ref_rad
        self.refs = [(0, 0.0, 0.0, 0.0)] * REF_SLOTS
        self.ref_step = 0
        self.theta = theta0
        self.have_p_prev = False
        self.steps = 0
        c.mode = MODE_CTRL  # the setpoints of the last SET_PRESSURES hold until the first step
        c.ack(t, seq)
        return True

    # ---- each telemetry tick -------------------------------------------------------------------
    def step(self, now: int) -> None:
        c, ctrl = self.core, self.ctrl
        assert ctrl is not None
        theta = self.signed_angle_rad()
        feed = bool(self.flags & CTRL_FEED_PRESSURE)
        p_now = self.signed_pressure_pa() if feed else 0.0
        k = (self.steps + 1) & 0xFFFFFFFF
        slot = self.refs[k % REF_SLOTS]
        if slot[0] == k:  # else the values in force stay (a CTRL_REF late or lost)
            self.ref_next = slot[1]
            if self.kind == KIND_TRACK:
                ctrl.set_next(slot[2], slot[3])
            self.ref_step = k
        if self.kind == KIND_SMC:
            delayed = ctrl.image.raw[130] != 0  # input_delay
            has = feed and (delayed or self.have_p_prev)
            status, u = ctrl.step(theta, self.ref_next, (p_now if delayed else self.p_prev)
                                  if has else None)  # fmt: skip
        else:
            status, u = ctrl.step(theta, self.ref_next)
        self.p_prev, self.have_p_prev = p_now, feed
        self.theta = theta
        self.steps = (self.steps + 1) & 0xFFFFFFFF
        if status != 0:
            c.trip(codec.Fault.ANGLE_LIMIT, now)
            return
        sp = [0] * 6
        if u >= 0.0:
            sp[self.chamber] = int(f32(f32(u * TENTH) + 0.5))
        elif self.flags & CTRL_OPPOSITE:
            sp[(self.chamber + 3) % 6] = int(f32(f32(-u * TENTH) + 0.5))
        c.setpoints = sp
        c.regulate(now)

    def status(self) -> codec.CtrlStatus:
        assert self.ctrl is not None
        u_cmd, u, s, aux = self.ctrl.signals()
        rs = self.ref_step if self.flags & CTRL_REF_STEP else None
        return codec.CtrlStatus(self.steps, self.theta, self.ref_next, u_cmd, u, s, aux, 0, rs)
