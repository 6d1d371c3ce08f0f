"""Serial port access: opening with one-line errors, a reader thread delivering frame payloads.

Built on pyserial's threaded ``ReaderThread``/``Protocol``: the thread reads, the ``Deframer``
splits at 0x00, each payload goes to a callback; a lost connection goes to another callback.
"""

from __future__ import annotations

import errno
import os
import threading
from collections.abc import Callable

import serial
import serial.threaded

from twin.rig import RigError
from twin.rig.protocol.framing import Deframer


def describe_open_error(port: str, exc: BaseException) -> str:
    """One line saying why ``port`` could not be opened."""
    code = getattr(exc, "errno", None)
    text = str(exc)
    if code == errno.ENOENT or "No such file" in text:
        return f"serial port {port} does not exist (is the board plugged in? try ls /dev/ttyACM*)"
    if code in (errno.EACCES, errno.EPERM) or "Permission denied" in text:
        return f"serial port {port}: permission denied (join the 'dialout' group or fix its mode)"
    if code == errno.EBUSY or "exclusively lock" in text or "busy" in text.lower():
        return f"serial port {port} is busy (another program has it open)"
    return (
        f"serial port {port}: cannot open ({text.splitlines()[0] if text else type(exc).__name__})"
    )


def open_port(port: str, baudrate: int = 115200) -> serial.Serial:
    """Open ``port`` (a device path or a pyserial URL) exclusively; raises :class:`RigError`."""
    if "://" not in port and not os.path.exists(port):
        raise RigError(describe_open_error(port, FileNotFoundError(errno.ENOENT, "No such file")))
    try:
        if "://" in port:
            return serial.serial_for_url(port, baudrate=baudrate, timeout=None)
        return serial.Serial(port, baudrate=baudrate, timeout=None, exclusive=True)
    except (serial.SerialException, OSError) as exc:
        raise RigError(describe_open_error(port, exc)) from exc


class _FrameProtocol(serial.threaded.Protocol):
    def __init__(self, link: SerialLink) -> None:
        self._link = link

    def data_received(self, data: bytes) -> None:
        self._link.bytes_in += len(data)
        for payload in self._link.deframer.feed(data):
            self._link.on_payload(payload)

    def connection_lost(self, exc: BaseException | None) -> None:
        self._link.on_lost(exc)


class SerialLink:
    """An open port with a reader thread; ``write`` sends bytes, payloads arrive on a callback."""

    def __init__(
        self,
        port: str,
        on_payload: Callable[[bytes], None],
        on_lost: Callable[[BaseException | None], None],
        baudrate: int = 115200,
    ) -> None:
        self.port = port
        self.deframer = Deframer()
        self.on_payload = on_payload
        self.on_lost = on_lost
        self.bytes_in = 0
        self._lock = threading.Lock()
        self.serial = open_port(port, baudrate)
        self._thread = serial.threaded.ReaderThread(self.serial, lambda: _FrameProtocol(self))
        self._thread.daemon = True
        self._thread.start()
        self._thread._connection_made.wait(2.0)

    @property
    def reader_thread_id(self) -> int | None:
        """The native id of the reader thread (for a real-time priority), None if unknown."""
        return self._thread.native_id or None

    def write(self, data: bytes) -> None:
        try:
            with self._lock:
                self.serial.write(data)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise RigError(f"rig at {self.port}: write failed ({exc})") from exc

    def close(self) -> None:
        try:
            self._thread.close()
        except Exception:  # closing must not hide the error that led here
            pass
