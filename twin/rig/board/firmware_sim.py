"""The rig firmware's ``.elf`` in simavr, through ``firmware/simavr/fw_bridge.c`` and ctypes.

The bridge is built at first use with the system C compiler against ``libsimavr`` (Debian's
``libsimavr-dev``; ``firmware/build.sh`` installs it) into ``$XDG_CACHE_HOME/softtwin`` (or
``~/.cache/softtwin``) under a name keyed by a hash of the source and the flags, as
``twin.physics.gas_native`` does. One :class:`SimulatedBoard` per process.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from twin.rig import RigError

ROOT = Path(__file__).resolve().parents[3]
SRC = ROOT / "firmware" / "simavr" / "fw_bridge.c"
BUILD = ROOT / "firmware" / "build"
IMAGE = BUILD / "softtwin_rig.elf"  # the sketch as flashed: no pressure sensors
IMAGE_SENSORS = BUILD / "softtwin_rig_sensors.elf"  # the same with sensors on A0..A5
INCLUDE = Path("/usr/include/simavr")
F_CPU_HZ = 16_000_000
_FLAGS = ["-O2", "-shared", "-fPIC", f"-I{INCLUDE}"]
_LIBS = ["-lsimavr"]
_lib: ctypes.CDLL | None = None


def library_path() -> Path:
    """Where the built bridge lives for this source and these flags."""
    if not SRC.exists():
        raise RigError(
            f"--firmware: {SRC} not found; allowed: a source checkout (editable install)"
        )
    key = hashlib.sha256(SRC.read_bytes() + " ".join(_FLAGS + _LIBS).encode()).hexdigest()[:16]
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "softtwin"
    return base / f"fw_bridge-{key}.so"


def _build(out: Path) -> None:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise RigError("--firmware: no C compiler (cc); allowed: install gcc")
    if not (INCLUDE / "sim_avr.h").exists():
        raise RigError(
            f"--firmware: {INCLUDE}/sim_avr.h not found; allowed: libsimavr-dev installed"
            " (firmware/build.sh installs it)"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        tmp_out = Path(tmp) / out.name
        cmd = [cc, *_FLAGS, str(SRC), "-o", str(tmp_out), *_LIBS]
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if res.returncode != 0:
            last = (res.stderr.strip().splitlines() or ["no message"])[-1]
            raise RigError(f"--firmware: building {SRC.name} failed: {last}")
        os.replace(tmp_out, out)  # atomic: concurrent builders never see half a library


def load() -> ctypes.CDLL:
    """The bridge library (built on first use); raises :class:`RigError` in one line."""
    global _lib
    if _lib is not None:
        return _lib
    path = library_path()
    if not path.exists():
        _build(path)
    try:
        lib = ctypes.CDLL(str(path))
    except OSError as exc:
        raise RigError(f"--firmware: cannot load {path.name} ({exc})") from exc
    vp, u64, u8p = ctypes.c_void_p, ctypes.c_uint64, ctypes.POINTER(ctypes.c_uint8)
    sig = {
        "fwb_open": (vp, [ctypes.c_char_p, ctypes.c_uint32, ctypes.c_int]),
        "fwb_run": (ctypes.c_int, [vp, u64]),
        "fwb_sensor": (None, [vp, ctypes.c_char_p, ctypes.c_uint]),
        "fwb_adc": (None, [vp, ctypes.c_int, ctypes.c_uint32]),
        "fwb_cycle": (u64, [vp]),
        "fwb_pins": (ctypes.c_uint8, [vp, ctypes.c_char]),
        "fwb_changes": (
            ctypes.c_uint,
            [vp, ctypes.POINTER(u64), u8p, u8p, ctypes.c_uint],
        ),
        "fwb_stats": (None, [vp, ctypes.POINTER(u64)]),
        "fwb_close": (None, [vp]),
    }
    for name, (res, args) in sig.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    _lib = lib
    return lib


# fwb_stats: the bridge's byte counts, then the sketch's timing markers (fw_bridge.c on_markers;
# *_cycles at 16 MHz; 0 where an image has no markers)
STAT_NAMES = ("host_rx_bytes", "host_tx_bytes", "host_tx_dropped", "sensor_rx_bytes",
              "pin_changes", "pin_changes_unlogged", "host_rx_lost", "sensor_rx_lost",
              "loop_passes", "loop_max_cycles", "ticks", "tick_max_cycles", "tick_gap_max_cycles",
              "tx_frames_dropped")  # fmt: skip


class SimulatedBoard:
    """An ATmega2560 at 16 MHz running ``elf``, its UART0 on the pty master ``fd``."""

    def __init__(self, elf: str | Path, fd: int, f_cpu_hz: int = F_CPU_HZ) -> None:
        elf = Path(elf)
        if not elf.is_file():
            raise RigError(f"--firmware = {elf}: no such file; allowed: a built .elf"
                           " (run firmware/build.sh)")  # fmt: skip
        with elf.open("rb") as fh:
            if fh.read(4) != b"\x7fELF":
                raise RigError(f"--firmware = {elf}: not an ELF file; allowed: an AVR .elf")
        self.lib = load()
        self.f_cpu_hz = f_cpu_hz
        self._b = self.lib.fwb_open(str(elf).encode(), f_cpu_hz, fd)
        if not self._b:
            raise RigError(f"--firmware = {elf}: simavr cannot load it; allowed: an AVR .elf")
        n = 256
        self._cyc = (ctypes.c_uint64 * n)()
        self._port = (ctypes.c_uint8 * n)()
        self._val = (ctypes.c_uint8 * n)()
        self._n = n

    @property
    def cycle(self) -> int:
        return int(self.lib.fwb_cycle(self._b))

    def run_to(self, cycle: int) -> int:
        """Run up to ``cycle``; 0, or simavr's state when the firmware stopped or crashed."""
        return int(self.lib.fwb_run(self._b, cycle))

    def sensor(self, data: bytes) -> None:
        """Bytes onto the sensor UART (UART1), received at its baud rate from now on."""
        self.lib.fwb_sensor(self._b, data, len(data))

    def adc_mv(self, channel: int, millivolts: float) -> None:
        self.lib.fwb_adc(self._b, channel, max(0, min(5000, round(millivolts))))

    def pins(self, port: str) -> int:
        return int(self.lib.fwb_pins(self._b, port.encode()))

    def changes(self) -> list[tuple[int, str, int]]:
        """Pin changes since the last call: (cycle, port letter, new pin values)."""
        out: list[tuple[int, str, int]] = []
        while True:
            k = self.lib.fwb_changes(self._b, self._cyc, self._port, self._val, self._n)
            out += [(self._cyc[i], chr(self._port[i]), self._val[i]) for i in range(k)]
            if k < self._n:
                return out

    def stats(self) -> dict[str, int]:
        buf = (ctypes.c_uint64 * len(STAT_NAMES))()
        self.lib.fwb_stats(self._b, buf)
        return dict(zip(STAT_NAMES, (int(v) for v in buf), strict=True))

    def close(self) -> None:
        if self._b:
            self.lib.fwb_close(self._b)
            self._b = None
