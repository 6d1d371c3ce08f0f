"""Codec, CRC, COBS and stream framing (no processes, no timing)."""

from __future__ import annotations

import random

import pytest

from twin.rig.board.core import format_sensor_line, parse_sensor_line
from twin.rig.protocol import codec
from twin.rig.protocol.framing import CobsError, Deframer, cobs_decode, cobs_encode, frame

ALL_MESSAGES = [
    codec.Hello(), codec.Ping(0xDEADBEEF), codec.Arm(), codec.Disarm(), codec.ExhaustAll(),
    codec.SetValves((1, 2, 3, 3, 2, 1)), codec.SetPressures((0, 1500, 0, 0, -5, 32767)),
    codec.Caps(), codec.Pong(7), codec.Ack(3, 65535), codec.Error(9, 3, 12),
    codec.Telemetry(0xFFFFFFFF, 2, 0x0F, 18000, -18000, 0xFFFF, 65535, (1, 2, 3, 1, 2, 3),
                    (-32768, 32767, 0, 1, -1, 100), 1, 2, 3),
]  # fmt: skip


def test_crc_check_value() -> None:
    assert codec.crc16(b"123456789") == 0x29B1


@pytest.mark.parametrize("msg", ALL_MESSAGES, ids=lambda m: m.TYPE.name)
def test_codec_round_trip(msg: codec.Message) -> None:
    for seq in (0, 1, 0x1234, 0xFFFF):
        seq2, back = codec.decode(codec.encode(msg, seq))
        assert (seq2, back) == (seq, msg)
        f = codec.encode_frame(msg, seq)
        assert f[0] == 0 and f[-1] == 0 and 0 not in f[1:-1]


def test_worked_example_frames_in_doc() -> None:
    # the examples printed in docs/rig-protocol.md
    assert codec.encode_frame(codec.Arm(), 1).hex(" ") == "00 03 03 01 03 fd a6 00"
    assert codec.encode_frame(codec.SetValves((1, 2, 3, 1, 2, 3)), 2).hex(" ") == (
        "00 03 05 02 09 01 02 03 01 02 03 d6 1b 00"
    )


def test_decode_rejects_bad_crc_type_length() -> None:
    p = bytearray(codec.encode(codec.Arm(), 5))
    p[1] ^= 1
    with pytest.raises(codec.CodecError, match="CRC"):
        codec.decode(bytes(p))
    with pytest.raises(codec.CodecError, match="unknown"):
        head = bytes([0x55, 0, 0])
        codec.decode(head + codec.crc16(head).to_bytes(2, "little"))
    with pytest.raises(codec.CodecError, match="length"):
        head = bytes([codec.MsgType.PING, 0, 0, 1])
        codec.decode(head + codec.crc16(head).to_bytes(2, "little"))


@pytest.mark.parametrize(
    "raw",
    [b"", b"\x00", b"\x00\x00\x00", bytes([1] * 253), bytes([1] * 254), bytes([1] * 255),
     bytes([1] * 254) + b"\x00", b"\x00" + bytes([7] * 254) + b"\x00", bytes(range(256)) * 2],
    ids=["empty", "zero", "zeros", "run253", "run254", "run255", "run254+0", "0+run254+0", "all"],
)  # fmt: skip
def test_cobs_edge_cases(raw: bytes) -> None:
    enc = cobs_encode(raw)
    assert 0 not in enc
    assert len(enc) <= len(raw) + len(raw) // 254 + 1
    assert cobs_decode(enc) == raw


def test_cobs_254_run_layout() -> None:
    assert cobs_encode(bytes([1] * 254)) == b"\xff" + bytes([1] * 254) + b"\x01"
    assert cobs_encode(b"\x00") == b"\x01\x01"


def test_cobs_rejects_malformed() -> None:
    for bad in (b"", b"\x05\x01", b"\x02\x00", b"\x00"):
        with pytest.raises(CobsError):
            cobs_decode(bad)


def test_cobs_random_round_trip() -> None:
    rng = random.Random(3)
    for _ in range(500):
        raw = bytes(
            rng.choice([0, 0, 1, 255, rng.getrandbits(8)]) for _ in range(rng.randint(0, 600))
        )
        assert cobs_decode(cobs_encode(raw)) == raw


def test_deframer_survives_garbage_drops_and_splits() -> None:
    """5% garbage, 2% dropped bytes, 20% split writes: bad frames counted, none mis-decoded."""
    rng = random.Random(42)
    sent = []
    stream = bytearray()
    for i in range(3000):
        msg = codec.Telemetry(board_time_us=i, angle_cdeg=i % 9000, sample_count=i & 0xFFFF)
        f = bytearray(codec.encode_frame(msg, i & 0xFFFF))
        if rng.random() < 0.05:
            f[rng.randrange(len(f))] = rng.getrandbits(8)  # garbage inside a frame
        if rng.random() < 0.05:
            stream += bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 20)))  # between
        if rng.random() < 0.02:
            del f[rng.randrange(len(f))]  # dropped byte
        stream += f
        sent.append(msg)
    d = Deframer()
    got, bad_crc = [], 0
    pos = 0
    while pos < len(stream):
        n = rng.randint(1, 40) if rng.random() < 0.2 else rng.randint(40, 400)
        for p in d.feed(bytes(stream[pos : pos + n])):
            try:
                got.append(codec.decode(p))
            except codec.CodecError:
                bad_crc += 1
        pos += n
    by_seq = {i & 0xFFFF: m for i, m in enumerate(sent)}
    assert all(by_seq[s] == m for s, m in got), "a corrupted frame was decoded as valid"
    assert len(got) > 0.85 * len(sent)
    assert d.stats.bad_frames + bad_crc > 0.05 * len(sent)
    assert len(got) + d.stats.bad_frames + bad_crc >= len(sent) * 0.99


def test_frame_rejects_oversize_payload() -> None:
    with pytest.raises(ValueError, match="payload length"):
        frame(bytes(65))


def test_sensor_line_round_trip_and_rejects() -> None:
    line = format_sensor_line(12.345, -179.999)
    assert line.startswith(b"$ORI,12.35,-180.00*") and line.endswith(b"\r\n")
    assert parse_sensor_line(line.decode().strip()[1:]) == (1235, -18000)
    assert parse_sensor_line("ORI,12.35,-18.00*00") is None  # checksum
    assert parse_sensor_line("ORI,12.35*00") is None
