"""The compiled gas model: ``_gas.c`` (with the engine plugin of ``_chambers.c``) built at first
use, run through ctypes or, once loaded, as the MuJoCo plugin "softtwin.chambers".

The C loop runs a whole control period (the physics steps with the gas between them) on the
``MjModel``/``MjData`` that Python owns, through their raw addresses. The shared library is built
with the system C compiler against the headers and ``libmujoco`` shipped in the mujoco wheel,
into ``$XDG_CACHE_HOME/softtwin`` (or ``~/.cache/softtwin``) under a name keyed by a hash of the
source, the compiler flags and the mujoco version and path. Without a compiler, or with
``SOFTTWIN_GAS=python``, ``load()`` returns None and the twin runs ``pneumatics.Pneumatics``
(one warning line on stderr when the build failed).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import mujoco
import numpy as np

from twin.physics.config import PneumaticsConfig
from twin.physics.pneumatics import PENDING_CAPACITY, Gas
from twin.plant import N_CHAMBERS, ValveState

_SRC = Path(__file__).with_name("_chambers.c")  # includes _gas.c; registers the plugin
_SOURCES = (_SRC, Path(__file__).with_name("_gas.c"))
_FLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math", "-shared", "-fPIC"]
_EXHAUST = int(ValveState.EXHAUST)
GAS_WARNING = 100
OUT_LEN = 20  # gas_ctx.out: see _gas.c
CMD_VALVES, CMD_PRESSURES = 1, 2
_lib: ctypes.CDLL | None = None
_tried = False

_D6 = ctypes.c_double * N_CHAMBERS
_I6 = ctypes.c_int * N_CHAMBERS


class GasState(ctypes.Structure):
    """Mirror of ``gas_state`` in _gas.c."""

    _fields_ = [
        ("p", _D6),
        ("p_prev", _D6),
        ("m", _D6),
        ("vol", _D6),
        ("vol_prev", _D6),
        ("sp", _D6),
        ("pend_t", (ctypes.c_double * PENDING_CAPACITY) * N_CHAMBERS),
        ("pend_s", (ctypes.c_int * PENDING_CAPACITY) * N_CHAMBERS),
        ("npend", _I6),
        ("valve", _I6),
        ("requested", _I6),
        ("k", ctypes.c_longlong),
    ]


class GasParams(ctypes.Structure):
    """Mirror of ``gas_params`` in _gas.c."""

    _fields_ = [
        (name, ctypes.c_double)
        for name in (
            "p_atm",
            "p_sup",
            "c_in",
            "c_out",
            "b",
            "t0",
            "n",
            "rho_atm",
            "rho_sup",
            "band",
            "delay",
            "h",
            "dead",
            "length",
            "c_wall",
        )
    ] + [
        ("area", _D6),
        ("ten0", _D6),
        ("ten_id", _I6),
        ("act_id", _I6),
        ("mean_force", ctypes.c_int),
    ]


class GasCtx(ctypes.Structure):
    """Mirror of ``gas_ctx`` in _gas.c (one control period's inputs and outputs)."""

    _fields_ = (
        [
            ("m", ctypes.c_void_p),
            ("d", ctypes.c_void_p),
            ("P", ctypes.c_void_p),
            ("S", ctypes.c_void_p),
            ("ring", ctypes.c_void_p),
            ("damp", ctypes.c_void_p),
        ]
        + [
            (name, ctypes.c_int)
            for name in (
                "nstep",
                "ring_len",
                "latency",
                "quat_adr",
                "gyro_adr",
                "accel_adr",
                "cmd_mode",
                "done",
            )
        ]
        + [
            ("cmd", _D6),
            ("out", ctypes.c_double * OUT_LEN),
            ("valve_out", ctypes.c_byte * N_CHAMBERS),
        ]
    )


def _mujoco_dir() -> Path:
    return Path(mujoco.__file__).resolve().parent


def library_path() -> Path:
    """Where the built library lives for this source, flags and mujoco."""
    mj = _mujoco_dir()
    key = hashlib.sha256(
        b"".join(p.read_bytes() for p in _SOURCES)
        + " ".join(_FLAGS).encode()
        + f"{mujoco.__version__}|{mj}".encode()
    ).hexdigest()[:16]
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "softtwin"
    return base / f"gas-{key}.so"


def _build(out: Path) -> None:
    mj = _mujoco_dir()
    libs = sorted(mj.glob("libmujoco.so*"))
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not libs or cc is None:
        raise OSError("no C compiler (cc) or no libmujoco in the mujoco package")
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        tmp_out = Path(tmp) / out.name
        cmd = [cc, *_FLAGS, f"-I{mj / 'include'}", str(_SRC), "-o", str(tmp_out)]
        cmd += [f"-l:{libs[0].name}", f"-L{mj}", f"-Wl,-rpath,{mj}", "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if res.returncode != 0:
            last = (res.stderr.strip().splitlines() or ["no message"])[-1]
            raise OSError(f"{Path(cc).name} exited with {res.returncode}: {last}")
        os.replace(tmp_out, out)  # atomic: concurrent builders never see half a library


def profiler_off() -> bool:
    """Clear ``mjcb_time``, the profiler timer the mujoco package installs: it reads the clock
    ~20 times per ``mj_step`` (~20 % of a step of this model, measured) to fill ``mjData.timer``,
    which nothing here reads. The physics is unchanged. ``SOFTTWIN_MUJOCO_PROFILER=1`` keeps it.
    Returns whether it is off."""
    global _profiler_checked
    if os.environ.get("SOFTTWIN_MUJOCO_PROFILER", "") == "1":
        return False
    if not _profiler_checked:
        _profiler_checked = True
        libs = sorted(_mujoco_dir().glob("libmujoco.so*"))
        try:
            cb = ctypes.c_void_p.in_dll(ctypes.CDLL(str(libs[0])), "mjcb_time")
            cb.value = None
        except (OSError, ValueError, IndexError):
            return False
    return True


_profiler_checked = False


def load() -> ctypes.CDLL | None:
    """The compiled gas library, built on first use; None for the pure-Python path. Loading it
    also switches MuJoCo's profiler timer off (``profiler_off``)."""
    global _lib, _tried
    profiler_off()
    if os.environ.get("SOFTTWIN_GAS", "").lower() == "python":
        return None
    if _tried:
        return _lib
    _tried = True
    try:
        path = library_path()
        if not path.exists():
            _build(path)
        lib = ctypes.CDLL(str(path))
    except OSError as exc:
        # one line on stderr through logging's last-resort handler (the CLI may configure it)
        logging.getLogger("softtwin").warning(
            "softtwin: compiled gas model unavailable (%s); using the slower Python one", exc
        )
        return None
    for name in ("gas_period", "gas_apply"):
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = ctypes.c_int, [ctypes.c_void_p]
    lib.ch_period.restype = None
    lib.ch_period.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
    lib.gas_steps.restype = ctypes.c_int
    lib.gas_steps.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
    _lib = lib
    return lib


class NativePneumatics:
    """``pneumatics.Pneumatics`` with its state in the C struct (same interface).

    ``attach`` binds it to a model and data for ``gas_period``; ``queue`` leaves a command for
    the next period's call (one ctypes call per period), ``command_*`` apply at once.
    """

    def __init__(
        self,
        lib: ctypes.CDLL,
        cfg: PneumaticsConfig,
        areas_m2: list[float],
        length_m: float,
        ten_ids: list[int],
        act_ids: list[int],
        mean_force: bool = False,
    ) -> None:
        self.lib, self.cfg = lib, cfg
        gas = Gas(cfg)
        self.gas = gas
        self.p_atm, self.p_sup = gas.p_atm, gas.p_sup
        P = GasParams()
        for name in ("p_atm", "p_sup", "c_in", "c_out", "b", "t0", "n", "rho_atm", "rho_sup"):
            setattr(P, name, getattr(gas, name))
        P.band, P.delay, P.c_wall = gas.band, gas.delay, gas.c_wall
        P.dead, P.length = cfg.dead_volume_m3, float(length_m)
        P.area[:] = [float(a) for a in areas_m2]
        P.ten_id[:], P.act_id[:] = list(ten_ids), list(act_ids)
        P.mean_force = int(mean_force)
        self.mean_force = bool(mean_force)
        self.P, self.S, self.ctx = P, GasState(), GasCtx()
        C = self.ctx
        C.P, C.S = ctypes.addressof(P), ctypes.addressof(self.S)
        self.ring = np.zeros((1, 4))
        C.ring, C.ring_len, C.latency = self.ring.ctypes.data, 1, 0
        self.ctx_address = ctypes.addressof(C)
        S = self.S
        self.p_abs = np.ctypeslib.as_array(S.p)
        self.mass = np.ctypeslib.as_array(S.m)
        self.volume = np.ctypeslib.as_array(S.vol)
        self._setpoint = np.ctypeslib.as_array(S.sp)
        self.valve = np.ctypeslib.as_array(S.valve)
        self._requested_view = np.ctypeslib.as_array(S.requested)
        self._npend = np.ctypeslib.as_array(S.npend)
        self.cmd = np.ctypeslib.as_array(C.cmd)
        self.out = np.ctypeslib.as_array(C.out)
        self.valve_out = np.ctypeslib.as_array(C.valve_out)

    def attach(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        nstep: int,
        latency_steps: int,
        sensor_adr: tuple[int, int, int],
        damp_explicit: np.ndarray | None = None,
    ) -> None:
        """Run ``nstep`` physics steps per ``gas_period`` on ``model``/``data`` (kept alive
        by the caller), sampling the quaternion ``latency_steps`` old; ``sensor_adr``: the
        sensordata addresses of the quaternion, gyro and accelerometer; ``damp_explicit``
        (nv) [N m s/rad]: the damping applied explicitly, ``qfrc_applied = -damp * qvel``
        before each step (None: none)."""
        C = self.ctx
        self._model, self._data = model, data
        if damp_explicit is None:
            self._damp, C.damp = None, None
        else:
            self._damp = np.ascontiguousarray(damp_explicit, dtype=float)
            if self._damp.shape != (model.nv,):
                raise ValueError(
                    f"damp_explicit has shape {self._damp.shape}; allowed: ({model.nv},)"
                )
            C.damp = self._damp.ctypes.data
        C.m, C.d, C.nstep = model._address, data._address, int(nstep)
        self.ring = np.zeros((latency_steps + 1, 4))
        C.ring, C.ring_len, C.latency = self.ring.ctypes.data, latency_steps + 1, latency_steps
        C.quat_adr, C.gyro_adr, C.accel_adr = (int(a) for a in sensor_adr)

    @property
    def ten0(self) -> list[float]:
        return list(self.P.ten0)

    @property
    def t(self) -> float:
        return self.S.k * self.P.h

    @property
    def _requested(self) -> np.ndarray:
        """The valve states last requested (by the user or the regulator), queue applied."""
        self._flush()
        return self._requested_view

    @property
    def setpoint_abs(self) -> list[float | None]:
        self._flush()
        return [None if np.isnan(s) else float(s) for s in self._setpoint]

    def pending(self, i: int) -> list[tuple[float, int]]:
        self._flush()
        S = self.S
        return [(S.pend_t[i][j], S.pend_s[i][j]) for j in range(S.npend[i])]

    def volumes_from_lengths(self, lengths_m) -> list[float]:
        P = self.P
        return [
            P.area[i] * (P.length + float(lengths_m[i]) - P.ten0[i]) + P.dead
            for i in range(N_CHAMBERS)
        ]

    def reset(self, gauge_pa, lengths_m, ten0_m, valves, h: float) -> None:
        """As ``Pneumatics.reset``."""
        self.ctx.cmd_mode = 0
        self.P.ten0[:] = [float(x) for x in ten0_m]
        self.P.h = float(h)
        vols = self.volumes_from_lengths(lengths_m)
        S = self.S
        for i in range(N_CHAMBERS):
            p = self.p_atm + float(gauge_pa[i])
            S.p[i], S.p_prev[i], S.vol[i], S.vol_prev[i] = p, p, vols[i], vols[i]
            S.m[i] = self.gas.mass(p, vols[i])
            S.valve[i] = S.requested[i] = int(valves[i])
            S.npend[i] = 0
            S.sp[i] = math_nan
        S.k = 0

    def gauge(self) -> np.ndarray:
        return self.p_abs - self.p_atm

    def queue(self, mode: int, values) -> None:
        """Leave a command (``CMD_VALVES`` states or ``CMD_PRESSURES`` gauge setpoints [Pa])
        for the start of the next ``gas_period``; a command already queued is applied first."""
        if self.ctx.cmd_mode:
            self._flush()
        self.cmd[:] = values
        self.ctx.cmd_mode = mode

    def _flush(self) -> None:
        if self.ctx.cmd_mode and self.lib.gas_apply(self.ctx_address):
            raise OverflowError(f"over {PENDING_CAPACITY} valve switches in flight")

    def command_valves(self, states, later_s: float = 0.0) -> None:
        """As ``Pneumatics.command_valves``: a switch lands ``later_s`` + the valve delay
        from now (the C code reads the delay when the command is applied, here)."""
        self.queue(CMD_VALVES, states)
        delay = self.P.delay
        self.P.delay = delay + float(later_s)
        try:
            self._flush()
        finally:
            self.P.delay = delay

    def command_pressures(self, setpoints_gauge_pa) -> None:
        self.queue(CMD_PRESSURES, setpoints_gauge_pa)
        self._flush()

    @property
    def steps_done(self) -> int:
        return self.ctx.done

    def steps(self, lengths_m, nstep: int) -> int:
        """The gas alone, ``nstep`` steps at fixed tendon lengths [m] (tests)."""
        buf = np.ascontiguousarray(lengths_m, dtype=float)
        return self.lib.gas_steps(self.ctx_address, buf.ctypes.data, nstep)


math_nan = float("nan")
