"""COBS byte stuffing and the 0x00-delimited stream deframer (protocol v1, docs/rig-protocol.md).

A frame on the wire is ``00 COBS(payload) 00``. The leading zero resynchronises a receiver after
garbage; empty frames (two zeros in a row) are ignored and not counted as bad.
"""

from __future__ import annotations

from dataclasses import dataclass

MAX_PAYLOAD = 64  # bytes of type + seq + body + CRC; the firmware's receive buffer
MAX_ENCODED = MAX_PAYLOAD + MAX_PAYLOAD // 254 + 1


class CobsError(ValueError):
    """Bytes that are not a valid COBS encoding."""


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data``; the result contains no 0x00 byte and is len(data)+1..+n/254+1."""
    out = bytearray()
    block = bytearray()
    for b in data:
        if b == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(b)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises :class:`CobsError` on a malformed encoding."""
    out = bytearray()
    i = 0
    n = len(data)
    if n == 0:
        raise CobsError("empty COBS block")
    while i < n:
        code = data[i]
        if code == 0:
            raise CobsError(f"zero byte at offset {i}")
        end = i + code
        if end > n:
            raise CobsError(f"code {code} at offset {i} runs past the end ({n} bytes)")
        block = data[i + 1 : end]
        if 0 in block:
            raise CobsError(f"zero byte inside block at offset {i}")
        out += block
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


def frame(payload: bytes) -> bytes:
    """``00 COBS(payload) 00``: one frame ready to write."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload length = {len(payload)} bytes; allowed: 1..{MAX_PAYLOAD}")
    return b"\x00" + cobs_encode(payload) + b"\x00"


@dataclass
class DeframerStats:
    frames: int = 0  # payloads delivered
    bad_frames: int = 0  # malformed COBS or oversize frames, dropped


class Deframer:
    """Split a byte stream at 0x00 and COBS-decode each piece; robust to splits and garbage."""

    def __init__(self, max_encoded: int = MAX_ENCODED) -> None:
        self._buf = bytearray()
        self._overflow = False
        self._max = max_encoded
        self.stats = DeframerStats()

    def feed(self, data: bytes) -> list[bytes]:
        """Consume ``data``; return the payloads of the frames it completed, in order."""
        out: list[bytes] = []
        for chunk_i, chunk in enumerate(data.split(b"\x00")):
            if chunk_i > 0:
                p = self._end_frame()
                if p is not None:
                    out.append(p)
            if chunk and not self._overflow:
                if len(self._buf) + len(chunk) > self._max:
                    self._overflow = True
                    self._buf.clear()
                else:
                    self._buf += chunk
        return out

    def _end_frame(self) -> bytes | None:
        if self._overflow:
            self._overflow = False
            self.stats.bad_frames += 1
            return None
        if not self._buf:
            return None
        raw = bytes(self._buf)
        self._buf.clear()
        try:
            payload = cobs_decode(raw)
        except CobsError:
            self.stats.bad_frames += 1
            return None
        self.stats.frames += 1
        return payload
