"""The controller on the board (protocol v2): parameter images and the firmware's C controller.

``controller_image(ctrl)`` packs a Python controller (``SmcController`` of the paper or the
robust variant, ``PidController``) into the byte image the board takes with CTRL_PARAMS: the C
structs ``st_smc_params`` (140 B) / ``st_pid_params`` (36 B) of
``firmware/softtwin_rig/controller.h``, little-endian float32 fields first, then u8 fields
(docs/rig-protocol.md sec. 8). The image's ``variant`` byte selects the robust variant's steps
(two-sample d_hat mean, its low-pass, adaptive switching gain, command deadband), its
``options`` byte the reference model (with ``tracking_pole``) and the switching average. A
board without ``codec.CAP_SMC_OPTIONS`` (firmware 0.1) takes only the first 132 bytes, which
carry every SMC without those options (``legacy=True``).

``CController`` runs ``firmware/softtwin_rig/controller.c`` itself, compiled for this host with
the system C compiler (float really 32-bit: ``-ffp-contract=off``, SSE on x86) and called through
ctypes: the virtual rig (``twin emulate``) computes the command with the board's own code and
float32 arithmetic, not with a Python re-statement of it.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import struct
import subprocess
import tempfile
from pathlib import Path

from controllers.base import U_UNITS, Y_UNITS, command_limits
from controllers.pid import PidController
from controllers.smc import SmcController
from twin.rig import RigError
from twin.rig.codec import KIND_PID, KIND_SMC

MAX_ORDER = 8
MAX_DELAY = 5
SMC_SIZE, SMC_SIZE_LEGACY, PID_SIZE = 140, 132, 36
SMC_PAPER, SMC_ROBUST = 0, 1  # st_smc_params.variant
OPT_REFERENCE_MODEL, OPT_SWITCHING_AVERAGE = 0x01, 0x02  # st_smc_params.options
IMAGE_CHUNK = 56  # image bytes per CTRL_PARAMS frame
SOURCE = Path(__file__).resolve().parents[2] / "firmware" / "softtwin_rig" / "controller.c"


def not_on_board_reason(ctrl: object, legacy: bool = False) -> str | None:
    """Why ``ctrl`` cannot run on the board (one phrase), or None when it can; ``legacy``: a
    board of firmware 0.1 (no ``codec.CAP_SMC_OPTIONS``)."""
    if isinstance(ctrl, PidController):
        return None
    if not isinstance(ctrl, SmcController):
        return f"controller {type(ctrl).__name__} has no on-board port (allowed: smc, pid)"
    p = ctrl.params
    if legacy and _options(ctrl):
        return (
            "SMC options reference_model / switching_average need a board announcing them in"
            " CAPS (firmware 0.2); use --smc paper or flash the current firmware"
        )
    if _robust(ctrl) and not p.dhat_nyquist_zero:
        return "SMC with gain decay, d_hat filter or deadband but no two-sample d_hat mean"
    m = ctrl.model
    if m.n > MAX_ORDER or m.m > MAX_ORDER or ctrl.input_delay > MAX_DELAY:
        return f"ARX orders {m.n}, {m.m} / delay {ctrl.input_delay}; allowed: <= 8, 8 / 5"
    return None


def _robust(c: SmcController) -> bool:
    """True when any step of the robust variant is active (else the paper's law exactly)."""
    p = c.params
    return bool(
        p.dhat_nyquist_zero or p.dhat_filter_s or p.gain_decay != 1.0 or p.command_deadband_pa
    )


def _options(c: SmcController) -> int:
    """The ``options`` byte of the image: reference model, switching average."""
    p = c.params
    return (OPT_REFERENCE_MODEL if p.reference_model else 0) | (
        OPT_SWITCHING_AVERAGE if p.switching_average else 0
    )


def smc_image(c: SmcController, legacy: bool = False) -> bytes:
    """The 140-byte ``st_smc_params`` image of an SmcController (model units, float32);
    ``legacy``: its first 132 bytes, for a board of firmware 0.1 (no options)."""
    m = c.model
    ys, us = Y_UNITS[m.y_unit], U_UNITS[m.u_unit]
    lo, hi = command_limits(float(c.params.p_max_pa), bool(c.params.allow_negative))
    imp = c.impedance
    a = [float(v) for v in m.A] + [0.0] * (MAX_ORDER - m.n)
    b = [float(v) for v in m.B] + [0.0] * (MAX_ORDER - m.m)
    head = [c.dt, lo, hi, c.params.theta_limit_rad, ys, us, m.y_offset, m.u_offset]
    head += [imp.c1, imp.c2, imp.c3, c.switching_gain * ys, c.boundary_width * ys]
    robust = _robust(c)
    extra = [c._lam, c._gdecay, c._db] if robust else [1.0, 1.0, 0.0]
    variant = SMC_ROBUST if robust else SMC_PAPER
    image = struct.pack("<32f4B", *head, *a, *b, *extra, m.n, m.m, c.input_delay, variant)
    if legacy:
        if _options(c):
            raise RigError(f"--on-board: {not_on_board_reason(c, legacy=True)}")
        return image
    return image + struct.pack("<f4B", c.params.tracking_pole, _options(c), 0, 0, 0)


def pid_image(c: PidController) -> bytes:
    """The 36-byte ``st_pid_params`` image of a PidController."""
    p = c.params
    lo, hi = command_limits(float(p.p_max_pa), bool(p.allow_negative))
    vals = [p.dt, lo, hi, p.theta_limit_rad, p.k1, p.k2, p.gain_pa_per_rad_s, p.epsilon_rad_s]
    return struct.pack("<8f4B", *vals, int(p.brake_only), int(p.anti_windup), 0, 0)


def controller_image(ctrl: object, legacy: bool = False) -> tuple[int, bytes]:
    """(kind, image) for CTRL_START / CTRL_PARAMS; raises :class:`RigError` when impossible.
    ``legacy``: for a board without ``codec.CAP_SMC_OPTIONS`` (the 132-byte SMC image)."""
    why = not_on_board_reason(ctrl, legacy)
    if why is not None:
        raise RigError(f"--on-board: {why}")
    if isinstance(ctrl, PidController):
        return KIND_PID, pid_image(ctrl)
    assert isinstance(ctrl, SmcController)
    return KIND_SMC, smc_image(ctrl, legacy)


def allows_negative(ctrl: object) -> bool:
    """True when the controller may command u < 0 (the opposite chamber)."""
    return bool(getattr(ctrl.params, "allow_negative", False))  # type: ignore[attr-defined]


# ---- the firmware's C controller on this host --------------------------------------------------
_LIB: ctypes.CDLL | None = None


def load_library() -> ctypes.CDLL:
    """``controller.c`` built once per source version into the temp dir; :class:`RigError`
    when there is no C compiler or no source (an installed package without ``firmware/``)."""
    global _LIB
    if _LIB is not None:
        return _LIB
    cc = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if cc is None or not SOURCE.is_file():
        raise RigError(f"on-board controller mirror: needs a C compiler and {SOURCE}")
    src = SOURCE.read_bytes() + (SOURCE.parent / "controller.h").read_bytes()
    tag = hashlib.sha256(src).hexdigest()[:16]
    out = Path(tempfile.gettempdir()) / f"softtwin_controller_{tag}_{os.getuid()}.so"
    if not out.exists():
        flags = ["-std=c11", "-O2", "-ffp-contract=off", "-shared", "-fPIC"]
        if platform.machine() in ("x86_64", "i686", "i386"):
            flags += ["-msse2", "-mfpmath=sse"]
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        build = subprocess.run([cc, *flags, str(SOURCE), "-o", str(tmp)], capture_output=True,
                               text=True)  # fmt: skip
        if build.returncode != 0:
            raise RigError(f"on-board controller mirror: {cc} failed: {build.stderr.strip()[:200]}")
        os.replace(tmp, out)
    _LIB = declare_controller_api(ctypes.CDLL(str(out)))
    return _LIB


def declare_controller_api(so: ctypes.CDLL) -> ctypes.CDLL:
    """``so`` (a host build of ``controller.c``) with the C signatures of its entry points."""
    f, i, p = ctypes.c_float, ctypes.c_int, ctypes.c_void_p
    so.st_smc_init.argtypes = so.st_pid_init.argtypes = [p, p]
    so.st_smc_reset.argtypes = [p, f, f, i, f]
    so.st_smc_step.argtypes = [p, f, f, i, f, ctypes.POINTER(f)]
    so.st_pid_reset.argtypes = [p, f, i, f]
    so.st_pid_step.argtypes = [p, f, f, ctypes.POINTER(f)]
    so.st_smc_signals.argtypes = [p, ctypes.POINTER(f)]
    so.st_smc_signals.restype = None
    return so


# offset in st_pid (controller.h) of the last step's signals, in floats after params
_PID_SIG = 36 + 4 * 6 + 4


class CController:
    """One instance of the C controller, from a parameter image."""

    def __init__(self, kind: int, image: bytes) -> None:
        lib = self.lib = load_library()
        self.kind = kind
        smc = kind == KIND_SMC
        size = lib.st_smc_state_size() if smc else lib.st_pid_state_size()
        self.state = ctypes.create_string_buffer(size)
        if smc and len(image) == SMC_SIZE_LEGACY:  # firmware 0.1 image: the options read as 0
            image = bytes(image) + bytes(SMC_SIZE - SMC_SIZE_LEGACY)
        self.image = ctypes.create_string_buffer(bytes(image), len(image))
        self._u = ctypes.c_float()
        init = lib.st_smc_init if smc else lib.st_pid_init
        self.init_code = int(init(self.state, self.image))

    def reset(self, theta0: float, u0: float, ref0: float) -> None:
        if self.kind == KIND_SMC:
            self.lib.st_smc_reset(self.state, theta0, u0, 1, ref0)
        else:
            self.lib.st_pid_reset(self.state, theta0, 1, ref0)

    def step(self, theta: float, ref: float, applied: float | None = None) -> tuple[int, float]:
        """(status, u [Pa]); status 0 = ST_OK."""
        if self.kind == KIND_SMC:
            has = applied is not None
            rc = self.lib.st_smc_step(self.state, theta, ref, int(has),
                                      applied if has else 0.0, ctypes.byref(self._u))  # fmt: skip
        else:
            rc = self.lib.st_pid_step(self.state, theta, ref, ctypes.byref(self._u))
        return int(rc), float(self._u.value)

    def signals(self) -> tuple[float, float, float, float]:
        """(u_cmd [Pa], u [Pa], s, aux) as CTRL_STATUS carries them (rig_onboard.cpp)."""
        raw = self.state.raw
        if self.kind == KIND_SMC:
            sig = (ctypes.c_float * 6)()
            self.lib.st_smc_signals(self.state, sig)
            s, d_hat, _v_eq, _v_sw, u_cmd, u = sig
            ys = struct.unpack_from("<f", raw, 16)[0]
            return u_cmd, u, _f32(s / ys), _f32(d_hat / ys)
        sigma, u_raw, u = struct.unpack_from("<3f", raw, _PID_SIG)
        integral = struct.unpack_from("<f", raw, 36 + 20)[0]
        return u_raw, u, sigma, integral


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]
