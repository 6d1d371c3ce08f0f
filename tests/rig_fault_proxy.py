"""A pty proxy between the host and the virtual rig that damages the link (no tests here).

    python tests/rig_fault_proxy.py EMULATOR_PTY CLEAN_LOG [--flip P] [--drop P] [--garbage P]
        [--stall-every-s S --stall-ms MS] [--cut-after-s S] [--max-s S] [--seed N]
        [--eat-board TYPE:N ...]

Prints the host-side pty path. Bytes from the host are appended to CLEAN_LOG as received, before
any damage, so a test can check that every frame the board accepted is one the host sent.
Damage is per byte in both directions (bit flip, drop), garbage bursts per chunk, stalls (no
forwarding either way, bytes pile up in the kernel as on a USB hiccup) and a cut (both ends closed,
the proxy exits). ``--eat-board 0x83:2`` removes the 2nd ACK the board sends (a reply lost on the
wire, deterministically). Ends itself after --max-s.
"""

from __future__ import annotations

import argparse
import os
import random
import select
import sys
import time
import tty

from twin.rig.board.emulator import open_pty
from twin.rig.protocol.framing import CobsError, cobs_decode


def damage(data: bytes, rng: random.Random, a: argparse.Namespace) -> bytes:
    out = bytearray()
    if a.garbage and rng.random() < a.garbage:
        out += bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 12)))
    for b in data:
        if a.drop and rng.random() < a.drop:
            continue
        if a.flip and rng.random() < a.flip:
            b ^= 1 << rng.randrange(8)
        out.append(b)
    return bytes(out)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("emulator")
    ap.add_argument("clean_log")
    ap.add_argument("--flip", type=float, default=0.0)
    ap.add_argument("--drop", type=float, default=0.0)
    ap.add_argument("--garbage", type=float, default=0.0)
    ap.add_argument("--stall-every-s", type=float, default=None)
    ap.add_argument("--stall-ms", type=float, default=0.0)
    ap.add_argument("--cut-after-s", type=float, default=None)
    ap.add_argument("--max-s", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eat-board", action="append", default=[], metavar="TYPE:N")
    a = ap.parse_args()
    eat = {(int(t, 0), int(n)) for t, n in (x.split(":") for x in a.eat_board)}
    seen: dict[int, int] = {}
    pending = bytearray()
    rng = random.Random(a.seed)
    emu = os.open(a.emulator, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    tty.setraw(emu)
    master, slave, path = open_pty()
    print(path, flush=True)
    log = open(a.clean_log, "ab", buffering=0)
    t0 = time.monotonic()
    host_seen = None  # damage and stalls start once the host has opened its end
    next_stall = None
    try:
        while True:
            now = time.monotonic()
            if now - t0 > a.max_s:
                return 0
            if host_seen is not None and a.cut_after_s is not None:
                if now - host_seen > a.cut_after_s:
                    return 0
            if next_stall is not None and now >= next_stall:
                time.sleep(a.stall_ms * 1e-3)
                next_stall = time.monotonic() + a.stall_every_s
                continue
            r, _, _ = select.select([master, emu], [], [], 0.01)
            if master in r:
                try:
                    data = os.read(master, 4096)
                except OSError:  # EIO: the host has not opened (or has closed) its end
                    data = b""
                    time.sleep(0.005)
                if data:
                    if host_seen is None:
                        host_seen = time.monotonic()
                        if a.stall_every_s:
                            next_stall = host_seen + a.stall_every_s
                    log.write(data)
                    _write(emu, damage(data, rng, a))
            if emu in r:
                try:
                    data = os.read(emu, 4096)
                except OSError:
                    data = b""
                if data and eat:
                    pending += data
                    data = _eat(pending, eat, seen)
                if data:
                    _write(master, damage(data, rng, a) if host_seen is not None else data)
    finally:
        log.close()
        for fd in (master, slave, emu):
            try:
                os.close(fd)
            except OSError:
                pass


def _eat(pending: bytearray, eat: set[tuple[int, int]], seen: dict[int, int]) -> bytes:
    """Complete frames from ``pending`` (consumed), minus the N-th frame of each eaten type."""
    out = bytearray()
    while (end := pending.find(0)) >= 0:
        chunk = bytes(pending[: end + 1])
        del pending[: end + 1]
        try:
            mtype = cobs_decode(chunk[:-1])[0] if len(chunk) > 1 else None
        except (CobsError, IndexError):
            mtype = None
        if mtype is not None:
            seen[mtype] = seen.get(mtype, 0) + 1
            if (mtype, seen[mtype]) in eat:
                continue
        out += chunk
    return bytes(out)


def _write(fd: int, data: bytes) -> None:
    while data:
        try:
            n = os.write(fd, data)
        except BlockingIOError:
            time.sleep(0.001)
            continue
        except OSError:
            return
        data = data[n:]


if __name__ == "__main__":
    sys.exit(main())
