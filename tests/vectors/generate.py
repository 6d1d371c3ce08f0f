"""Write the shared test vectors from the Python codec and safety core (the reference).

    PYTHONPATH=. python tests/vectors/generate.py      # rewrites tests/vectors/*.txt

``firmware/tests/test_rig_core.cpp`` replays them against the C++ firmware core byte for byte;
``tests/test_rig_vectors.py`` checks the files are current and runs the C++ test.
"""

from __future__ import annotations

import random
import struct
from pathlib import Path

import onboard  # tests/vectors/onboard.py: the on-board controller reference

from twin.rig.board.core import RigCore, format_sensor_line, parse_sensor_line
from twin.rig.board.onboard import OnBoard
from twin.rig.protocol import codec
from twin.rig.protocol.framing import cobs_encode, frame

HERE = Path(__file__).resolve().parent
U32 = 0xFFFFFFFF


def _h(b: bytes) -> str:
    return b.hex() if b else "-"


def codec_lines() -> list[str]:
    rng = random.Random(1)
    out = ["# crc <data> <crc16>; cobs <raw> <encoded>; frame <type> <seq> <body> <frame>"]
    for data in (b"123456789", b"", b"\x00", bytes(range(256))):
        out.append(f"crc {_h(data)} {codec.crc16(data):04x}")
    raws = [b"", b"\x00", b"\x00\x00", b"\x11\x00\x22", bytes([1] * 253), bytes([1] * 254)]
    raws += [bytes([1] * 255), bytes([1] * 254) + b"\x00", b"\x00" + bytes([7] * 254)]
    raws += [
        bytes(rng.choice([0, 0, 1, 2, 255]) for _ in range(rng.randint(1, 64))) for _ in range(20)
    ]
    for raw in raws:
        out.append(f"cobs {_h(raw)} {_h(cobs_encode(raw))}")
    msgs = [
        codec.Hello(), codec.Ping(0xDEADBEEF), codec.Arm(), codec.Disarm(), codec.ExhaustAll(),
        codec.SetValves((1, 2, 3, 3, 2, 1)), codec.SetPressures((0, 1500, 0, 0, 0, 6000)),
        codec.Caps(), codec.Pong(1), codec.Ack(3, 7), codec.Error(4, 5, 9),
        codec.Telemetry(123456, 1, 0, 1234, -9000, 12, 77, (1, 2, 3, 3, 3, 3),
                        (1500, -32768, 0, 0, 0, 0), 99, 2, 1),
        codec.Telemetry(123456, 1, 0, 1234, -9000, 12, 77, (1, 2, 3, 3, 3, 3),
                        (1500, -32768, 0, 0, 0, 0), 99, 2, 1, 0xFFFFFF00, 255),  # v3
        codec.caps_v2(), codec.CtrlParams(56, bytes(range(56))),
        codec.CtrlStart(1, 3, 3, 0, 120, 0xBEEF, 2000.0, -0.125), codec.CtrlRef(0.25),
        codec.CtrlRef(0.25, -1500.5, 0.125),
        codec.CtrlStatus(7, 0.5, -0.25, 12345.5, 40000.0, 1e-3, -2e-4, 752),
        codec.CtrlRef(0.25, step=0x01020304), codec.CtrlRef(0.25, -1500.5, 0.125, step=9),
        codec.CtrlStatus(7, 0.5, -0.25, 12345.5, 40000.0, 1e-3, -2e-4, 752, 6),  # CTRL_REF_STEP
    ]  # fmt: skip
    for i, m in enumerate(msgs):
        seq = (i * 4099) & 0xFFFF
        out.append(f"frame {int(m.TYPE):02x} {seq} {_h(m.body())} {_h(codec.encode_frame(m, seq))}")
    return out


def sensor_lines() -> list[str]:
    cases = [
        format_sensor_line(12.34, -90.0), format_sensor_line(0.0, 179.999),
        format_sensor_line(180.0, -180.0), b"$ORI,1.5,2*00\r\n", b"$ORI,1.5,2\r\n",
        b"$ORI,-1.00,0.00*00\r\n", b"$ORI,1.234,0.00*00\r\n", b"$ORI,1000.00,0.00*00\r\n",
        b"$ORX,1.00,0.00*00\r\n", b"$ORI,1.00,0.00,5*00\r\n", b"$ORI,1.,0.00*00\r\n",
    ]  # fmt: skip
    out = ["# sensor <line without $ and newline> <ok 0/1> <angle_cdeg> <direction_cdeg>"]
    for raw in cases:
        text = raw.decode().strip().lstrip("$")
        if b"*00" in raw:  # fix the checksum so that only the field under test is wrong
            x = 0
            for ch in text[:-3]:
                x ^= ord(ch)
            text = f"{text[:-3]}*{x:02X}"
        r = parse_sensor_line(text)
        out.append(f"sensor {text} {int(r is not None)} {r[0] if r else 0} {r[1] if r else 0}")
    return out


CFG = codec.Caps(
    fw_major=0, fw_minor=1, fw_patch=0, chambers_fitted=0x3F, pressure_fitted=0x03,
    telemetry_period_us=20000, watchdog_ms=100, link_timeout_ms=200,
    angle_limit_cdeg=3000, max_pressure_dapa=5000, pressure_band_dapa=50,
)  # fmt: skip


# a v3 board (telemetry with the valve states' apply time), as firmware rig_core.h announces it
CFG_V3 = codec.caps_v3(**{k: getattr(CFG, k) for k in (
    "fw_major", "fw_minor", "fw_patch", "chambers_fitted", "pressure_fitted",
    "telemetry_period_us", "watchdog_ms", "link_timeout_ms", "angle_limit_cdeg",
    "max_pressure_dapa", "pressure_band_dapa")})  # fmt: skip


def scenario_lines(seed: int = 7, cfg: codec.Caps = CFG) -> list[str]:
    """Events fed to a core starting near the u32 wrap; each line carries the expected output."""
    rng = random.Random(seed)
    emitted = bytearray()
    t0 = 0xFFFF0000
    core = RigCore(cfg, t0, emitted.extend, v2=OnBoard)  # the firmware has its v2 part
    c = cfg
    lines = [
        "# cfg fw_major fw_minor fw_patch chambers_fitted pressure_fitted period_us watchdog_ms"
        " link_timeout_ms angle_limit_cdeg max_pressure_dapa band_dapa t0_us",
        f"cfg {c.fw_major} {c.fw_minor} {c.fw_patch} {c.chambers_fitted} {c.pressure_fitted}"
        f" {c.telemetry_period_us} {c.watchdog_ms} {c.link_timeout_ms} {c.angle_limit_cdeg}"
        f" {c.max_pressure_dapa} {c.pressure_band_dapa} {t0}",
        "# ev <host|sensor|pressure|poll> <t_us> <data hex | chamber:value | -> <output hex>"
        " <state> <faults> <valves>",
    ]
    t = t0
    seq = [0]

    def ev(kind: str, arg: str, dt_us: int = 0) -> None:
        nonlocal t
        t = (t + dt_us) & U32
        emitted.clear()
        if kind == "host":
            core.on_host_bytes(bytes.fromhex(arg.strip("-")), t)
        elif kind == "sensor":
            core.on_sensor_bytes(bytes.fromhex(arg.strip("-")), t)
        elif kind == "pressure":
            i, v = arg.split(":")
            core.set_pressure_dapa(int(i), int(v))
        else:
            core.poll(t)
        valves = "".join(str(v) for v in core.valves)
        lines.append(
            f"ev {kind} {t} {arg} {_h(bytes(emitted))} {int(core.state)} {core.faults} {valves}"
        )

    def host(msg: codec.Message, dt_us: int = 1000) -> None:
        ev("host", codec.encode_frame(msg, seq[0]).hex(), dt_us)
        seq[0] += 1

    def sensor(angle: float, direction: float = 0.0, dt_us: int = 1000) -> None:
        ev("sensor", format_sensor_line(angle, direction).hex(), dt_us)

    def polls(n: int, dt_us: int = 5000) -> None:
        for _ in range(n):
            ev("poll", "-", dt_us)

    ev("poll", "-")
    host(codec.Hello())
    host(codec.Arm())  # no sensor yet: SENSOR_LINK_DOWN
    sensor(5.0, 30.0)
    host(codec.Arm())
    host(codec.SetValves((1, 2, 3, 1, 2, 3)))
    polls(5)
    ev("host", "00" + "ab" * 10 + "00", 100)  # garbage: bad frame
    bad = bytearray(codec.encode(codec.SetValves((1,) * 6), 99))
    bad[4] ^= 0x40
    ev("host", frame(bytes(bad)).hex(), 100)  # CRC error
    ev("host", "00" + "01" * 80 + "00", 100)  # oversize
    host(codec.SetValves((1, 2, 4, 1, 2, 3)))  # BAD_VALUE
    head = struct.pack("<BH", 0x55, 5)
    ev("host", frame(head + struct.pack("<H", codec.crc16(head))).hex())  # UNKNOWN_TYPE
    head = struct.pack("<BH", codec.MsgType.ARM, 6) + b"x"
    ev("host", frame(head + struct.pack("<H", codec.crc16(head))).hex())  # BAD_LENGTH
    host(codec.SetPressures((100, 100, 100, 0, 0, 0)))  # chamber 2 has no sensor
    host(codec.SetPressures((100, -1, 0, 0, 0, 0)))  # out of range
    host(codec.SetPressures((1500, 800, 0, 0, 0, 0)))
    for p0, p1 in ((0, 0), (1460, 700), (1600, 800), (1500, 900)):
        ev("pressure", f"0:{p0}")
        ev("pressure", f"1:{p1}")
        sensor(10.0, 60.0)
        polls(1)
    host(codec.Ping(42))
    ev("pressure", "0:5200")
    polls(1)  # PRESSURE_LIMIT
    host(codec.SetValves((1,) * 6))  # FAULT_LATCHED
    sensor(10.0, 60.0)
    host(codec.Arm())  # LIMIT_ACTIVE
    ev("pressure", "0:100")
    host(codec.Arm())
    sensor(35.0, 120.0)
    polls(1)  # ANGLE_LIMIT
    sensor(2.0, 120.0)
    host(codec.Arm())
    host(codec.SetValves((2,) * 6))
    for _ in range(30):  # watchdog trips after 100 ms without a command
        sensor(2.0, 120.0, 2000)
        polls(1, 3000)
    host(codec.Arm())
    host(codec.SetValves((1, 1, 2, 2, 3, 3)))
    for _ in range(20):  # sensor silent: link trips after 200 ms
        host(codec.SetValves((1, 1, 2, 2, 3, 3)), 5000)
        polls(1, 10000)
    host(codec.Disarm())
    host(codec.ExhaustAll())
    # fuzz: valid, corrupted and split frames, sensor lines and noise at random times
    for _ in range(400):
        r = rng.random()
        dt = rng.randint(0, 30000)
        if r < 0.3:
            m = rng.choice(
                [
                    codec.Arm(), codec.Disarm(), codec.Ping(rng.getrandbits(32)),
                    codec.SetValves(tuple(rng.randint(0, 4) for _ in range(6))),
                    codec.SetPressures(tuple(rng.randint(-10, 6000) for _ in range(6))),
                    codec.ExhaustAll(), codec.Hello(),
                ]
            )  # fmt: skip
            data = bytearray(codec.encode_frame(m, seq[0]))
            seq[0] += 1
            if rng.random() < 0.2:
                data[rng.randrange(len(data))] = rng.getrandbits(8)
            cut = rng.randrange(len(data) + 1)
            ev("host", _h(bytes(data[:cut])), dt)
            if cut < len(data):
                ev("host", _h(bytes(data[cut:])), rng.randint(0, 2000))
        elif r < 0.55:
            line = bytearray(format_sensor_line(rng.uniform(0, 40), rng.uniform(-180, 180)))
            if rng.random() < 0.15:
                line[rng.randrange(len(line))] = rng.getrandbits(8)
            ev("sensor", line.hex(), dt)
        elif r < 0.65:
            ev("pressure", f"{rng.randrange(6)}:{rng.randint(-100, 6000)}")
        elif r < 0.7:
            ev("host", bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 12))).hex(), dt)
        else:
            ev("poll", "-", dt)
    return lines


def write_all(directory: Path = HERE) -> dict[str, str]:
    files = render_all()
    for name, text in files.items():
        (directory / name).write_text(text)
    return files


def render_all() -> dict[str, str]:
    return {
        "codec.txt": "\n".join(codec_lines()) + "\n",
        "sensor.txt": "\n".join(sensor_lines()) + "\n",
        "scenario.txt": "\n".join(scenario_lines()) + "\n",
        "scenario_v3.txt": "\n".join(scenario_lines(cfg=CFG_V3)) + "\n",
        "controller.txt": onboard.render(),
        "track.txt": onboard.render_track(),
    }


if __name__ == "__main__":
    for name in write_all():
        print(HERE / name)
