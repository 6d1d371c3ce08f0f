"""The firmware's C controller on this host (the board side of protocol v2).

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

from twin.rig import RigError
from twin.rig.protocol.codec import KIND_SMC, KIND_TRACK
from twin.rig.protocol.image import SMC_SIZE, SMC_SIZE_LEGACY

SOURCE = Path(__file__).resolve().parents[3] / "firmware" / "softtwin_rig" / "controller.c"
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
    so.st_track_init.argtypes = [p, p]
    so.st_track_reset.argtypes = [p, f, f]
    so.st_track_reset.restype = None
    so.st_track_set_next.argtypes = [p, f, f]
    so.st_track_step.argtypes = [p, f, ctypes.POINTER(f)]
    so.st_track_signals.argtypes = [p, ctypes.POINTER(f)]
    so.st_track_signals.restype = None
    return so


# offset in st_pid (controller.h) of the last step's signals, in floats after params
_PID_SIG = 36 + 4 * 6 + 4


class CController:
    """One instance of the C controller, from a parameter image."""

    def __init__(self, kind: int, image: bytes) -> None:
        lib = self.lib = load_library()
        self.kind = kind
        smc, track = kind == KIND_SMC, kind == KIND_TRACK
        size = (lib.st_smc_state_size() if smc else lib.st_track_state_size() if track
                else lib.st_pid_state_size())  # fmt: skip
        self.state = ctypes.create_string_buffer(size)
        if smc and len(image) == SMC_SIZE_LEGACY:  # firmware 0.1 image: the options read as 0
            image = bytes(image) + bytes(SMC_SIZE - SMC_SIZE_LEGACY)
        self.image = ctypes.create_string_buffer(bytes(image), len(image))
        self._u = ctypes.c_float()
        init = lib.st_smc_init if smc else lib.st_track_init if track else lib.st_pid_init
        self.init_code = int(init(self.state, self.image))

    def reset(self, theta0: float, u0: float, ref0: float) -> None:
        if self.kind == KIND_SMC:
            self.lib.st_smc_reset(self.state, theta0, u0, 1, ref0)
        elif self.kind == KIND_TRACK:
            self.lib.st_track_reset(self.state, theta0, u0)
        else:
            self.lib.st_pid_reset(self.state, theta0, 1, ref0)

    def set_next(self, u_ff_pa: float, target_rad: float) -> int:
        """The tracking kind's next feedforward [Pa] and target [rad]; status 0 = ST_OK."""
        return int(self.lib.st_track_set_next(self.state, u_ff_pa, target_rad))

    def step(self, theta: float, ref: float, applied: float | None = None) -> tuple[int, float]:
        """(status, u [Pa]); status 0 = ST_OK (the tracking kind ignores ``ref``)."""
        if self.kind == KIND_TRACK:
            rc = self.lib.st_track_step(self.state, theta, ctypes.byref(self._u))
        elif self.kind == KIND_SMC:
            has = applied is not None
            rc = self.lib.st_smc_step(self.state, theta, ref, int(has),
                                      applied if has else 0.0, ctypes.byref(self._u))  # fmt: skip
        else:
            rc = self.lib.st_pid_step(self.state, theta, ref, ctypes.byref(self._u))
        return int(rc), float(self._u.value)

    def signals(self) -> tuple[float, float, float, float]:
        """(u_cmd [Pa], u [Pa], s, aux) as CTRL_STATUS carries them (rig_onboard.cpp; the
        tracking kind: s [rad/s], aux = e [rad])."""
        raw = self.state.raw
        if self.kind == KIND_TRACK:
            sig = (ctypes.c_float * 6)()
            self.lib.st_track_signals(self.state, sig)
            e, s, _u_ff, _u_sw, u_cmd, u = sig
            return u_cmd, u, s, e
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
