"""Background load for rig tests: CPU-bound processes and a disk writer that fsyncs.

``with machine_load(cpu=3, disk_dir=tmp):`` starts the processes, yields their PIDs and ends
them by PID in a ``finally`` (SIGKILL, then reaped). Used by the load test and to reproduce
watchdog trips by hand:

    python scripts/machine_load.py --cpu 3 --disk /tmp/loaddir --seconds 60
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

_SPIN = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end: pass\n"
_DISK = (
    "import os, time\n"
    "end = time.monotonic() + {s}\n"
    "buf = os.urandom(1 << 16)\n"
    "with open({p!r}, 'wb') as fh:\n"
    "    while time.monotonic() < end:\n"
    "        for _ in range(16): fh.write(buf)\n"
    "        fh.flush(); os.fsync(fh.fileno())\n"
    "        if fh.tell() > 64 << 20: fh.seek(0); fh.truncate()\n"
)


@contextlib.contextmanager
def machine_load(cpu: int = 3, disk_dir: str | Path | None = None,
                 max_s: float = 300.0) -> Iterator[list[int]]:  # fmt: skip
    """``cpu`` busy-loop processes and (``disk_dir``) one 1 MiB-per-fsync writer; their PIDs.

    Each process also ends itself after ``max_s`` seconds, so nothing outlives a crashed test.
    """
    procs: list[subprocess.Popen] = []
    try:
        for _ in range(cpu):
            procs.append(subprocess.Popen([sys.executable, "-c", _SPIN.format(s=max_s)]))
        if disk_dir is not None:
            path = Path(disk_dir) / "load.bin"
            path.parent.mkdir(parents=True, exist_ok=True)
            code = _DISK.format(s=max_s, p=str(path))
            procs.append(subprocess.Popen([sys.executable, "-c", code]))
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(p.pid, signal.SIGKILL)
        for p in procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(5)
        if disk_dir is not None:
            with contextlib.suppress(OSError):
                (Path(disk_dir) / "load.bin").unlink()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python scripts/machine_load.py", description=__doc__)
    ap.add_argument("--cpu", type=int, default=3)
    ap.add_argument("--disk", default=None, metavar="DIR")
    ap.add_argument("--seconds", type=float, default=60.0)
    a = ap.parse_args(argv)

    def stop(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    # SIGTERM and SIGINT both end the load (SIGINT is ignored in background jobs of a shell)
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    with machine_load(a.cpu, a.disk, a.seconds + 5) as pids:
        print(" ".join(map(str, pids)), flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            time.sleep(a.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
