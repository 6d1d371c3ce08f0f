"""Protocol v3: the board reports when it applied the valve states (issue 24, item 4).

TELEMETRY v3 appends ``valves_since_us`` (board clock of the last change of the ``valves``
field) and ``valve_changes`` (their count, u8). Checked on the bytes (the layout of
docs/rig-protocol.md, packed by hand), on the board core (a command's arrival time, not the
telemetry's), and through the host: the log columns a calibration replays.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from twin.rig.board.core import RigCore
from twin.rig.host.driver import sample_from_telemetry
from twin.rig.protocol import codec

BASE = (123456, 1, 0, 1234, -9000, 12, 77, (1, 2, 3, 3, 3, 3), (1500, -32768, 0, 0, 0, 0), 99, 2, 1)


def test_v3_telemetry_bytes_and_v2_compatibility():
    v3 = codec.Telemetry(*BASE, 0xFFFFFF00, 255)
    body = v3.body()
    assert len(body) == 44 and len(codec.Telemetry(*BASE).body()) == 39
    assert body[:39] == codec.Telemetry(*BASE).body()  # v2's layout unchanged, fields appended
    assert body[39:] == bytes([0x00, 0xFF, 0xFF, 0xFF, 0xFF])  # u32 LE, then u8
    assert codec.Telemetry.from_body(body) == v3
    old = codec.Telemetry.from_body(codec.Telemetry(*BASE).body())
    assert old.valves_since_us is None and old.valve_changes is None
    with pytest.raises(codec.CodecError, match=r"length = 40; allowed: 39 \(v1, v2\) or 44"):
        codec.Telemetry.from_body(body[:40])
    # the host's SI sample: the apply time across the u32 wrap, on the unwrapped clock
    s = sample_from_telemetry(codec.Telemetry(*BASE, 0xFFFFFF00, 255), 5, 0.0, 1000.0)
    assert s.valves_since_s == pytest.approx(1000.0 - (123456 + 256) * 1e-6, abs=1e-9)
    assert s.valve_changes == 255
    assert math.isnan(sample_from_telemetry(old, 5, 0.0, 1000.0).valves_since_s)


def _telemetry(frames: bytearray) -> list[codec.Telemetry]:
    from twin.rig.protocol.framing import Deframer

    out = []
    for p in Deframer().feed(bytes(frames)):
        _, msg = codec.decode(p)
        if isinstance(msg, codec.Telemetry):
            out.append(msg)
    return out


def _armed_core(version: int) -> tuple[RigCore, bytearray, Callable[[codec.Message, int], None]]:
    out = bytearray()
    core = RigCore(codec.caps_v2(protocol_version=version), 1000, out.extend)
    seq = [0]

    def host(msg: codec.Message, t: int) -> None:
        core.on_host_bytes(codec.encode_frame(msg, seq[0]), t)
        seq[0] += 1

    core.on_sensor_bytes(b"$ORI,1.00,0.00*" + b"%02X\r\n" % _xor("ORI,1.00,0.00"), 2000)
    host(codec.Arm(), 3000)
    return core, out, host


def _xor(text: str) -> int:
    x = 0
    for ch in text:
        x ^= ord(ch)
    return x


def test_the_core_stamps_a_change_when_the_command_arrives():
    core, out, host = _armed_core(3)
    host(codec.SetValves((1, 3, 3, 3, 3, 3)), 27_345)  # late in its period
    host(codec.SetValves((1, 3, 3, 3, 3, 3)), 41_000)  # resent: no change
    out.clear()
    core.poll(41_000)  # telemetry due at 21 000 + 20 000
    (t,) = _telemetry(out)
    assert t.valves == (1, 3, 3, 3, 3, 3)
    assert t.valves_since_us == 27_345 and t.valve_changes == 1
    host(codec.SetValves((2, 3, 3, 3, 3, 3)), 50_010)
    host(codec.SetValves((3, 3, 3, 3, 3, 3)), 55_020)  # two changes within one period
    out.clear()
    core.poll(61_000)
    (t,) = _telemetry(out)
    assert t.valves_since_us == 55_020 and t.valve_changes == 3  # the host sees the jump
    # a v2 board sends the 39-byte frame
    core2, out2, host2 = _armed_core(2)
    host2(codec.SetValves((1, 3, 3, 3, 3, 3)), 27_345)
    out2.clear()
    core2.poll(41_000)
    (t2,) = _telemetry(out2)
    assert t2.valves_since_us is None
