"""Protocol v2 on the C++ core (host build): the controller on the board, driven with frames
built by the Python codec (twin.rig.protocol.framing / codec.crc16, independent of the C++ codec).

Checks: CAPS v2; the upload / start / reference messages and their refusals; that the
CTRL_STATUS command equals the Python SmcController's for the angle the board measured and the
pressure it was fed (1e-5 of the command range); the setpoints reach the regulator; and that
watchdog, sensor-link loss and the angle limit still trip in controller mode.
"""

from __future__ import annotations

import math
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twin.rig.board.core import format_sensor_line
from twin.rig.protocol.codec import crc16
from twin.rig.protocol.framing import cobs_decode, frame

ROOT = Path(__file__).resolve().parents[1]
FW = ROOT / "firmware"
sys.path.insert(0, str(ROOT / "tests" / "vectors"))
import onboard  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("g++") is None, reason="g++ not installed")

CTRL_PARAMS, CTRL_START, CTRL_REF, CTRL_STATUS = 0x08, 0x09, 0x0A, 0x85
ARM, HELLO, CAPS, ACK, TELEMETRY, ERROR = 0x03, 0x01, 0x81, 0x83, 0x84, 0x8F
OPPOSITE, FEED = 0x01, 0x02
T0 = 1_000_000
PERIOD = 20_000


@pytest.fixture(scope="module")
def driver_exe(tmp_path_factory: pytest.TempPathFactory) -> Path:
    exe = tmp_path_factory.mktemp("drv") / "core_driver"
    src = [FW / "tests" / "driver" / "core_driver.cpp", *sorted((FW / "softtwin_rig").glob("*.c*"))]
    cmd = ["g++", "-std=c++17", "-Wall", "-Wextra", "-Werror", "-O1",
           f"-I{FW / 'softtwin_rig'}", *map(str, src), "-o", str(exe)]  # fmt: skip
    build = subprocess.run(cmd, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    return exe


class Board:
    """The core behind a pipe; ``send`` returns the decoded (type, seq, body) frames it wrote."""

    def __init__(self, exe: Path, pressure_fitted: int = 0x09) -> None:
        self.p = subprocess.Popen([str(exe)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  text=True)  # fmt: skip
        assert self._cmd(f"cfg {pressure_fitted} 7000 6000 {T0}") == "ok"
        self.seq = 0
        self.state = self.faults = 0
        self.valves = ""

    def _cmd(self, line: str) -> str:
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()
        return self.p.stdout.readline().strip()

    def _run(self, line: str) -> list[tuple[int, int, bytes]]:
        out, state, faults, self.valves = self._cmd(line).split()
        self.state, self.faults = int(state), int(faults)
        frames = []
        if out != "-":
            for chunk in bytes.fromhex(out).split(b"\x00"):
                if chunk:
                    payload = cobs_decode(chunk)
                    assert crc16(payload[:-2]) == struct.unpack("<H", payload[-2:])[0]
                    frames.append((payload[0], payload[1] | payload[2] << 8, payload[3:-2]))
        return frames

    def send(self, t: int, mtype: int, body: bytes = b"") -> list[tuple[int, int, bytes]]:
        head = struct.pack("<BH", mtype, self.seq) + body
        self.seq += 1
        return self._run(f"host {t} {frame(head + struct.pack('<H', crc16(head))).hex()}")

    def sensor(self, t: int, theta_rad: float) -> None:
        """A sample bending the top away from chamber 0 by |theta| (toward 180 or 0 deg)."""
        direction = 180.0 if theta_rad >= 0 else 0.0
        line = format_sensor_line(abs(math.degrees(theta_rad)), direction).decode().strip()
        assert self._run(f"sensor {t} {line}") == []

    def pressure(self, t: int, chamber: int, dapa: int) -> None:
        self._run(f"pressure {t} {chamber} {dapa}")

    def poll(self, t: int) -> list[tuple[int, int, bytes]]:
        return self._run(f"poll {t}")

    def close(self) -> None:
        self.p.stdin.close()
        self.p.wait(timeout=10)


def upload(board: Board, t: int, image: bytes) -> None:
    for off in range(0, len(image), 56):
        assert board.send(t, CTRL_PARAMS, bytes([off]) + image[off : off + 56])[0][0] == ACK


def start_body(kind: int, image: bytes, u0: float = 0.0, flags: int = OPPOSITE | FEED) -> bytes:
    return struct.pack("<4BHHff", kind, 0, flags, 0, len(image), crc16(image), u0, 0.0)


def smc(variant: str = "robust") -> tuple:
    """The default (robust) SMC unless ``variant``; input delay 1: fed the pressure measured now."""
    py, _, _ = onboard._smc("3,3", "SI", 1, 0.8, variant)
    return py, onboard.smc_image(py)


def armed_board(exe: Path, t: int = T0 + 1000) -> Board:
    b = Board(exe)
    b.sensor(t, 0.35)
    assert b.send(t, ARM)[0][0] == ACK
    return b


def test_caps_v2_announces_the_controller(driver_exe: Path) -> None:
    b = Board(driver_exe)
    (mtype, _, body), *_ = b.send(T0, HELLO, b"\x02")
    assert mtype == CAPS and len(body) == 23
    # v3 (issue 24: the telemetry's valve apply time) keeps v2's CAPS layout
    assert body[0] == 3 and body[19:23] == bytes([0x1F, 140, 8, 5])  # SMC PID opt. track ref_step
    b.close()


@pytest.mark.parametrize("variant", ["paper", "robust"])
def test_onboard_smc_commands_match_python_and_drive_the_regulator(driver_exe, variant) -> None:
    py, image = smc(variant)
    t = T0 + 1000
    b = armed_board(driver_exe, t)
    upload(b, t, image)
    u0 = 2000.0
    assert b.send(t, CTRL_START, start_body(1, image, u0))[0][0] == ACK
    status = [f for f in b.poll(T0 + PERIOD) if f[0] == CTRL_STATUS]
    theta0 = struct.unpack_from("<f", status[0][2], 4)[0]  # the first step at the first tick
    assert theta0 == pytest.approx(0.35, abs=1e-4)  # 0.01 deg wire quantisation
    py.reset(theta0, u0, theta_ref_rad=0.0)
    rel, setpoint_ok, inflated, n = [], 0, 0, 60
    first = struct.unpack("<I5f", status[0][2][:24])
    p_ch0 = p_ch3 = 0
    rel.append(abs(first[4] - py.step(first[1], 0.0, u_applied_prev=0.0)) / 80e3)
    theta = 0.35
    for k in range(2, n):
        tk = T0 + k * PERIOD
        theta *= 0.93
        b.sensor(tk - 3000, theta)
        b.pressure(tk - 2000, 0, p_ch0)
        b.pressure(tk - 2000, 3, p_ch3)
        assert b.send(tk - 1000, CTRL_REF, struct.pack("<f", 0.0)) == []
        frames = b.poll(tk)
        assert [f[0] for f in frames] == [TELEMETRY, CTRL_STATUS]
        steps, th, ref, _u_cmd, u, *_ = struct.unpack("<I6fH", frames[1][2])
        assert steps == k and ref == 0.0
        assert th == pytest.approx(theta, abs=2e-4)
        applied = (p_ch0 - p_ch3) * 10.0  # the signed pressure the board measured
        rel.append(abs(u - py.step(th, 0.0, u_applied_prev=applied)) / 80e3)
        # the regulator follows the setpoint of u: chamber 0 for u > 0, chamber 3 for u < 0
        sp = round(abs(u) / 10.0)
        ch, other = (0, 3) if u >= 0 else (3, 0)
        p_now = p_ch0 if ch == 0 else p_ch3
        # the regulator never drives away from the setpoint (it may hold while a switch is in
        # flight or the prediction says the flow already reaches it): below the band inflate or
        # hold, above it exhaust or hold, vent at 0
        band = 200
        allowed = (
            "3" if sp == 0 else "12" if p_now < sp - band else "32" if p_now > sp + band else "123"
        )
        setpoint_ok += b.valves[ch] in allowed and b.valves[other] == "3"
        inflated += b.valves[ch] == "1"
        # the chambers reach 70 % of the new setpoint by the next sample
        p_ch0 = round(0.3 * p_ch0 + 0.7 * (sp if ch == 0 else 0))
        p_ch3 = round(0.3 * p_ch3 + 0.7 * (sp if ch == 3 else 0))
    assert max(rel) <= 1e-5, f"max rel diff {max(rel):.3g}"
    assert setpoint_ok == n - 2 and inflated >= 5
    assert b.state == 1 and b.faults == 0
    b.close()


def run_controller(exe: Path) -> tuple[Board, int]:
    _py, image = smc()
    t = T0 + 1000
    b = armed_board(exe, t)
    upload(b, t, image)
    assert b.send(t, CTRL_START, start_body(1, image))[0][0] == ACK
    for k in range(1, 4):
        b.sensor(T0 + k * PERIOD - 500, 0.3)
        b.send(T0 + k * PERIOD - 400, CTRL_REF, struct.pack("<f", 0.0))
        assert CTRL_STATUS in [f[0] for f in b.poll(T0 + k * PERIOD)]
    return b, T0 + 3 * PERIOD


def test_watchdog_still_trips_in_controller_mode(driver_exe: Path) -> None:
    b, t = run_controller(driver_exe)
    for k in range(1, 7):  # sensor samples keep coming, the host falls silent
        b.sensor(t + k * PERIOD - 500, 0.3)
        b.poll(t + k * PERIOD)
    assert b.state == 2 and b.faults & 0x01 and b.valves == "333333"
    assert CTRL_STATUS not in [f[0] for f in b.poll(t + 8 * PERIOD)]
    b.close()


def test_sensor_link_loss_and_angle_limit_trip_in_controller_mode(driver_exe: Path) -> None:
    b, t = run_controller(driver_exe)
    for k in range(1, 13):  # host keeps the reference coming, the sensor falls silent
        b.send(t + k * PERIOD - 400, CTRL_REF, struct.pack("<f", 0.0))
        b.poll(t + k * PERIOD)
    assert b.state == 2 and b.faults & 0x08 and b.valves == "333333"
    b.close()
    b, t = run_controller(driver_exe)
    b.sensor(t + 100, math.radians(75.0))  # above angle_limit 70 deg
    b.poll(t + 200)
    assert b.state == 2 and b.faults & 0x04 and b.valves == "333333"
    b.close()


def err(frames: list) -> int:
    (mtype, _, body), *_ = frames
    assert mtype == ERROR
    return body[0]


def test_refusals(driver_exe: Path) -> None:
    _py, image = smc()
    t = T0 + 1000
    b = Board(driver_exe)
    b.sensor(t, 0.3)
    upload(b, t, image)
    assert err(b.send(t, CTRL_START, start_body(1, image))) == 4  # NOT_ARMED
    assert err(b.send(t, CTRL_REF, struct.pack("<f", 0.0))) == 4
    assert b.send(t, ARM)[0][0] == ACK
    assert err(b.send(t, CTRL_REF, struct.pack("<f", 0.0))) == 12  # CTRL_NOT_RUNNING
    assert err(b.send(t, CTRL_PARAMS, bytes([100]) + bytes(41))) == 3  # past 140 bytes
    bad = bytearray(start_body(1, image))
    bad[6] ^= 1  # CRC of the image
    assert err(b.send(t, CTRL_START, bytes(bad))) == 11  # CTRL_PARAMS_INVALID
    assert err(b.send(t, CTRL_START, start_body(2, image))) == 11  # length of a PID image
    assert err(b.send(t, CTRL_START, start_body(1, image, flags=FEED))) == 7  # u < 0 needs opp.
    assert err(b.send(t, CTRL_START, start_body(1, image)[:15])) == 2  # BAD_LENGTH
    # the 132-byte image of firmware 0.1 is accepted (options read as 0), 136 bytes are not
    assert err(b.send(t, CTRL_START, start_body(1, image[:136]))) == 11
    legacy = onboard.smc_image(onboard._smc("3,3", "SI", 1, 0.8, "robust_steps")[0], legacy=True)
    upload(b, t, legacy)
    assert b.send(t, CTRL_START, start_body(1, legacy))[0][0] == ACK
    assert b.send(t, ARM)[0][0] == ACK  # stops the controller
    upload(b, t, image)
    assert b.send(t, CTRL_START, start_body(1, image))[0][0] == ACK
    assert err(b.send(t, CTRL_PARAMS, bytes([0, 1]))) == 10  # CTRL_ACTIVE
    assert err(b.send(t, CTRL_REF, struct.pack("<f", 2.0))) == 3  # beyond theta_limit
    b.close()
    nosensor = Board(driver_exe, pressure_fitted=0x01)  # opposite chamber 3 has no sensor
    nosensor.sensor(t, 0.3)
    upload(nosensor, t, image)
    assert nosensor.send(t, ARM)[0][0] == ACK
    assert err(nosensor.send(t, CTRL_START, start_body(1, image))) == 6  # NO_PRESSURE_SENSOR
    nosensor.close()


def test_pid_runs_on_board(driver_exe: Path) -> None:
    from controllers.pid import PidController, PidParams

    py = PidController(PidParams(dt=0.02, k1=3.0, k2=4.0, gain_pa_per_rad_s=2e4,
                                 epsilon_rad_s=0.05, p_max_pa=40e3))  # fmt: skip
    image = onboard.pid_image(py)
    t = T0 + 1000
    b = armed_board(driver_exe, t)
    upload(b, t, image)
    assert b.send(t, CTRL_START, start_body(2, image, flags=OPPOSITE))[0][0] == ACK
    us, rel = [], []
    for k in range(1, 30):
        theta = 0.35 * math.cos(0.3 * (k - 1))  # k = 1: the sample the board started from
        b.sensor(T0 + k * PERIOD - 500, theta)
        b.send(T0 + k * PERIOD - 400, CTRL_REF, struct.pack("<f", 0.0))
        frames = b.poll(T0 + k * PERIOD)
        _, th, _, _, u, *_ = struct.unpack("<I6fH", frames[1][2])
        if k == 1:
            py.reset(th, theta_ref_rad=0.0)
        rel.append(abs(u - py.step(th, 0.0)) / 80e3)
        us.append(u)
    assert np.count_nonzero(us) > 5
    assert max(rel) <= 1e-5
    b.close()


def track_image_k0(limit: float = 1.0) -> bytes:
    """A tracking image with K = 0 and no deadband: u = clip(u_ff), so each CTRL_STATUS command
    names the CTRL_REF (its u_ff) that the step used; span 2."""
    return struct.pack("<8f4B", 0.02, -40e3, 40e3, limit, 8.0, 3.0, 0.0, 0.0, 2, 0, 0, 0)


def test_indexed_references_are_applied_at_their_own_step(driver_exe: Path) -> None:
    """CTRL_START flag CTRL_REF_STEP (0x04): CTRL_REF = u32 step + values, held in a ring of 4;
    each step uses the values sent for it, a missing one leaves the older in force (and the
    34-byte CTRL_STATUS says which step's values it used), a late one is taken without effect,
    one beyond the ring is refused."""
    image = track_image_k0()
    t = T0 + 1000
    b = armed_board(driver_exe, t)
    upload(b, t, image)
    assert b.send(t, CTRL_START, start_body(3, image, 500.0, OPPOSITE | 0x04))[0][0] == ACK

    def ref(step: int, u_ff: float) -> list:
        return b.send(t, CTRL_REF, struct.pack("<I3f", step, 0.0, u_ff, 0.3))

    assert err(b.send(t, CTRL_REF, struct.pack("<3f", 0.0, 1.0, 0.3))) == 2  # 12 B: BAD_LENGTH
    for j in (1, 2, 3, 4):
        assert ref(j, 1000.0 * j + 0.5) == []  # taken silently (it is a command: watchdog fed)
    assert err(ref(5, 1.0)) == 3  # step 5 is beyond the ring (4 ahead of step 0 run)
    assert err(b.send(t, CTRL_REF, struct.pack("<I3f", 2, 0.0, math.inf, 0.3))) == 3
    got = []
    for k in range(1, 9):
        t = T0 + k * PERIOD
        b.sensor(t - 500, 0.3)
        if k == 5:
            assert ref(5, 99.0) == []  # in time for step 5 (now within the ring)
        if k == 6:
            assert ref(5, 77.0) == []  # for a step already run: taken, no effect
            assert ref(7, 7000.5) == []
            assert err(ref(11, 1.0)) == 3  # beyond step 5 + 4
        frames = [f for f in b.poll(t) if f[0] == CTRL_STATUS]
        assert len(frames) == 1 and len(frames[0][2]) == 34
        steps, _th, _ref, u_cmd, u, _s, _e, _us, ref_step = struct.unpack("<I6fHI", frames[0][2])
        assert u == u_cmd  # within the range, no deadband
        got.append((steps, u_cmd, ref_step))
    want = [(1, 1000.5, 1), (2, 2000.5, 2), (3, 3000.5, 3), (4, 4000.5, 4), (5, 99.0, 5),
            (6, 99.0, 5), (7, 7000.5, 7), (8, 7000.5, 7)]  # fmt: skip
    assert [(s, pytest.approx(u, abs=1e-3), r) for s, u, r in want] == got
    assert b.state == 1 and b.faults == 0
    b.close()


def test_unindexed_session_keeps_the_30_byte_status(driver_exe: Path) -> None:
    """Without the flag (an older host) CTRL_REF is 12 bytes for the next step and CTRL_STATUS
    30 bytes, as before CAP_REF_STEP; the 16-byte form is then refused."""
    image = track_image_k0()
    t = T0 + 1000
    b = armed_board(driver_exe, t)
    upload(b, t, image)
    assert b.send(t, CTRL_START, start_body(3, image, 500.0, OPPOSITE))[0][0] == ACK
    assert err(b.send(t, CTRL_REF, struct.pack("<I3f", 1, 0.0, 1.0, 0.3))) == 2
    us = []
    for k in range(1, 4):
        t = T0 + k * PERIOD
        b.sensor(t - 500, 0.3)
        if k > 1:
            assert b.send(t - 400, CTRL_REF, struct.pack("<3f", 0.0, 100.0 * k, 0.3)) == []
        (status,) = [f for f in b.poll(t) if f[0] == CTRL_STATUS]
        assert len(status[2]) == 30
        us.append(struct.unpack_from("<f", status[2], 12)[0])
    assert us == [500.0, 200.0, 300.0]  # CTRL_START's u0, then each CTRL_REF at the next step
    b.close()
