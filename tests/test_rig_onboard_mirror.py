"""The virtual rig's on-board controller (twin.rig.board.onboard + the firmware's controller.c
through ctypes) against the firmware's C++ core (host build, tests/driver/core_driver.cpp): the
same events - handshake, upload, start, a closed loop of 150 periods on a plant driven by the
board's own commands, refusals, a watchdog trip, a PID run - must give the same bytes out.

The plant's response and every host frame come from the Python side, so both cores see
identical inputs; any difference in a CAPS, ACK, ERROR, TELEMETRY or CTRL_STATUS byte (the
float32 signed angle, the command, s, d_hat, the setpoints' rounding, the regulator's valves)
fails the test.
"""

from __future__ import annotations

import math
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from twin.rig.board.core import RigCore, format_sensor_line
from twin.rig.board.onboard import OnBoard
from twin.rig.protocol import codec
from twin.rig.protocol.image import controller_image

ROOT = Path(__file__).resolve().parents[1]
FW = ROOT / "firmware"
sys.path.insert(0, str(ROOT / "tests" / "vectors"))
import onboard  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("g++") is None, reason="g++ not installed")
T0, PERIOD = 1_000_000, 20_000


@pytest.fixture(scope="module")
def driver_exe(tmp_path_factory: pytest.TempPathFactory) -> Path:
    exe = tmp_path_factory.mktemp("mirror") / "core_driver"
    src = [FW / "tests" / "driver" / "core_driver.cpp", *sorted((FW / "softtwin_rig").glob("*.c*"))]
    cmd = ["g++", "-std=c++17", "-O1", f"-I{FW / 'softtwin_rig'}", *map(str, src), "-o", str(exe)]
    build = subprocess.run(cmd, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    return exe


class Pair:
    """The C++ core and the Python core fed the same events; outputs compared at each."""

    def __init__(self, exe: Path, fitted: int = 0x09) -> None:
        self.cpp = subprocess.Popen([str(exe)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                    text=True)  # fmt: skip
        assert self._cpp(f"cfg {fitted} 7000 6000 {T0}") == "ok"
        self.out = bytearray()
        # the firmware announces v3 (the telemetry with the valve states' apply time)
        self.py = RigCore(codec.caps_v3(pressure_fitted=fitted), T0, self.out.extend, v2=OnBoard)
        self.seq = 0
        self.events = 0

    def _cpp(self, line: str) -> str:
        assert self.cpp.stdin is not None and self.cpp.stdout is not None
        self.cpp.stdin.write(line + "\n")
        self.cpp.stdin.flush()
        return self.cpp.stdout.readline().strip()

    def _both(self, line: str, apply: object) -> bytes:
        self.out.clear()
        apply()  # type: ignore[operator]
        want = self._cpp(line).split()
        got = self.out.hex() or "-"
        valves = "".join(str(v) for v in self.py.valves)
        assert [got, str(int(self.py.state)), str(self.py.faults), valves] == want, line
        self.events += 1
        return bytes(self.out)

    def host(self, t: int, msg: codec.Message) -> bytes:
        data = codec.encode_frame(msg, self.seq)
        self.seq += 1
        return self._both(f"host {t} {data.hex()}", lambda: self.py.on_host_bytes(data, t))

    def sensor(self, t: int, angle_deg: float, direction_deg: float) -> None:
        line = format_sensor_line(angle_deg, direction_deg)
        text = line.decode().strip()
        self._both(f"sensor {t} {text}", lambda: self.py.on_sensor_bytes(line, t))

    def pressure(self, t: int, ch: int, dapa: int) -> None:
        self._both(f"pressure {t} {ch} {dapa}", lambda: self.py.set_pressure_dapa(ch, dapa))

    def poll(self, t: int) -> list[codec.Message]:
        raw = self._both(f"poll {t}", lambda: self.py.poll(t))
        from twin.rig.protocol.framing import Deframer

        return [codec.decode(p)[1] for p in Deframer().feed(raw)]

    def close(self) -> None:
        assert self.cpp.stdin is not None
        self.cpp.stdin.close()
        self.cpp.wait(timeout=10)


def upload_and_start(b: Pair, t: int, ctrl: object, u0: float, flags: int) -> None:
    kind, image = controller_image(ctrl)
    for off in range(0, len(image), 56):
        b.host(t, codec.CtrlParams(off, image[off : off + 56]))
    b.host(t, codec.CtrlStart(kind, 0, flags, 0, len(image), codec.crc16(image), u0, 0.0))


@pytest.mark.parametrize("variant", ["paper", "robust"])
def test_virtual_rig_matches_the_firmware_core_byte_for_byte(driver_exe: Path, variant) -> None:
    b = Pair(driver_exe)
    t = T0 + 500
    b.host(t, codec.Hello())
    b.host(t, codec.CtrlRef(0.0))  # not armed
    b.sensor(t + 100, 20.0, 180.0)
    b.host(t + 200, codec.Arm())
    b.host(t + 300, codec.CtrlRef(0.0))  # CTRL_NOT_RUNNING
    py, _, _ = onboard._smc("3,3", "SI", 1, 0.8, variant)
    kind, image = controller_image(py)
    b.host(t + 400, codec.CtrlStart(kind, 0, 3, 0, len(image), codec.crc16(image), 0.0, 0.0))  # CRC
    b.host(t + 500, codec.SetPressures((1500, 0, 0, 0, 0, 0)))
    upload_and_start(b, t + 600, py, 15000.0, codec.CTRL_OPPOSITE | codec.CTRL_FEED_PRESSURE)
    b.host(t + 700, codec.CtrlParams(0, b"\x00"))  # CTRL_ACTIVE
    theta, w, p0, p3, steps = math.radians(20.0), 0.0, 1500, 0, 0
    for k in range(1, 151):
        tk = T0 + k * PERIOD
        ang, direction = abs(math.degrees(theta)), (180.0 if theta >= 0 else 0.0) + 0.37 * k
        b.sensor(tk - 3000, ang, (direction + 180.0) % 360.0 - 180.0)
        b.pressure(tk - 2500, 0, p0)
        b.pressure(tk - 2400, 3, p3)
        b.host(tk - 2000, codec.CtrlRef(0.05 * math.sin(0.1 * k)))
        for f in b.poll(tk):
            if isinstance(f, codec.CtrlStatus):
                steps = f.steps
                u = f.u_pa
                p0 += round(0.6 * ((u / 10 if u > 0 else 0) - p0))
                p3 += round(0.6 * ((-u / 10 if u < 0 else 0) - p3))
        acc = -80.0 * theta - 4.0 * w + 2e-5 * (p0 - p3) * 10.0
        w += 0.02 * acc
        theta += 0.02 * w
        b.poll(tk + 5000)  # a poll between ticks: the regulator only
    assert steps == 150 and b.py.state == codec.RigState.ARMED
    for k in range(151, 160):  # the host falls silent: the watchdog trips, the controller stops
        b.sensor(T0 + k * PERIOD - 3000, 1.0, 180.0)
        b.poll(T0 + k * PERIOD)
    assert b.py.state == codec.RigState.FAULT and b.py.faults & codec.Fault.WATCHDOG
    b.close()
    assert b.events > 900


def test_virtual_rig_pid_matches_the_firmware_core(driver_exe: Path) -> None:
    b = Pair(driver_exe, fitted=0x3F)
    b.sensor(T0 + 100, 30.0, 175.0)
    b.host(T0 + 200, codec.Arm())
    pid = onboard.PidController(onboard.PidParams(dt=0.02, k1=3.0, k2=4.0, gain_pa_per_rad_s=2e4,
                                epsilon_rad_s=0.05, p_max_pa=40e3))  # fmt: skip
    upload_and_start(b, T0 + 300, pid, 0.0, codec.CTRL_OPPOSITE)
    theta = math.radians(30.0)
    for k in range(1, 101):
        tk = T0 + k * PERIOD
        theta *= 0.97
        b.sensor(tk - 3000, math.degrees(theta), 175.0)
        b.host(tk - 2000, codec.CtrlRef(0.0))
        frames = b.poll(tk)
        assert [type(f).__name__ for f in frames] == ["Telemetry", "CtrlStatus"]
    b.sensor(T0 + 101 * PERIOD - 3000, 75.0, 175.0)  # beyond the angle limit: trips
    b.host(T0 + 101 * PERIOD - 2000, codec.CtrlRef(0.0))
    b.poll(T0 + 101 * PERIOD)
    assert b.py.state == codec.RigState.FAULT and b.py.faults & codec.Fault.ANGLE_LIMIT
    assert struct.calcsize(codec.CtrlStatus.FMT) == 30
    b.close()


def test_virtual_rig_tracking_smc_matches_the_firmware_core_and_the_python_law(driver_exe) -> None:
    """The tracking SMC's feedback on the board (KIND_TRACK, 12-byte CTRL_REF with the host
    shadow's u_ff and target): both cores byte for byte, and each CTRL_STATUS command equal to
    the Python TrackingSmc stepped with the board's own angle (float32 tolerance)."""
    b = Pair(driver_exe)
    b.sensor(T0 + 100, 30.0, 180.0)
    b.host(T0 + 200, codec.Arm())
    ctrl, _, _ = onboard._track(False, 0.012, 1e-4, 2)
    ref_law, _, _ = onboard._track(False, 0.012, 1e-4, 2)
    shadow, _, _ = onboard._track(False, 0.012, 1e-4, 2)
    kind, image = controller_image(ctrl)
    assert kind == codec.KIND_TRACK and len(image) == 36
    theta0 = onboard.f32(math.radians(30.0))
    ref_law.reset(theta0, 15000.0, theta_ref_rad=0.0)
    shadow.reset(theta0, 15000.0, theta_ref_rad=0.0)
    shadow.step(0.0, 0.0)  # the first step's u_ff goes in CTRL_START's u0 (as the host does)
    first = shadow.signals()
    upload_and_start(b, T0 + 300, ctrl, first["u_ff"], codec.CTRL_OPPOSITE)
    b.host(T0 + 400, codec.CtrlRef(0.0))  # 4 bytes for the tracking kind: BAD_LENGTH
    theta, w, diffs, us = math.radians(30.0), 0.0, [], []
    for k in range(1, 121):
        tk = T0 + k * PERIOD
        b.sensor(tk - 3000, abs(math.degrees(theta)), 180.0 if theta >= 0 else 0.0)
        if k > 1:  # no CTRL_REF before the first step: it runs on CTRL_START's values
            shadow.step(0.0, 0.0)
            sig = shadow.signals()
            b.host(tk - 2000, codec.CtrlRef(0.0, sig["u_ff"], -sig["e"]))
        for f in b.poll(tk):
            if isinstance(f, codec.CtrlStatus):
                u_ref = ref_law.step(f.theta_rad, 0.0)
                diffs.append(abs(f.u_pa - u_ref))
                assert f.aux == pytest.approx(ref_law.signals()["e"], abs=1e-6)
                u = f.u_pa
                us.append(u)
        acc = -60.0 * theta - 3.0 * w + 2.5e-5 * u
        w += 0.02 * acc
        theta += 0.02 * w
    assert len(diffs) == 120 and b.py.state == codec.RigState.ARMED
    assert max(diffs) <= 1e-5 * 80e3, max(diffs)
    assert sum(abs(x) > 1000.0 for x in us) > 50 and len(set(us)) > 50  # the law at work
    b.close()


def test_virtual_rig_indexed_references_match_the_firmware_core(driver_exe) -> None:
    """CTRL_REF_STEP (the ring of 4 by step): both cores byte for byte while the host sends
    0-3 references a period for steps behind, at, ahead of and beyond the ring, and each
    34-byte CTRL_STATUS names the step whose values it used: its own when one came in time."""
    import random

    rng = random.Random(5)
    b = Pair(driver_exe)
    b.sensor(T0 + 100, 30.0, 180.0)
    b.host(T0 + 200, codec.Arm())
    ctrl, _, _ = onboard._track(False, 0.012, 1e-4, 2)
    flags = codec.CTRL_OPPOSITE | codec.CTRL_REF_STEP
    upload_and_start(b, T0 + 300, ctrl, 12000.0, flags)
    b.host(T0 + 400, codec.CtrlRef(0.0, 100.0, 0.4))  # 12 bytes in an indexed session
    sent: dict[int, float] = {}
    own = late = 0
    for k in range(1, 151):
        tk = T0 + k * PERIOD
        b.sensor(tk - 3000, 30.0 - 0.1 * k, 180.0)
        for i in range(rng.choice((1, 1, 2, 3))):
            # steps run, due, ahead and beyond the ring; the first always taken (watchdog)
            j = k + (rng.randint(-2, 2) if i == 0 else rng.randint(-2, 5))
            if j >= 1:
                u_ff = round(rng.uniform(-20e3, 30e3), 1)
                b.host(tk - 2000, codec.CtrlRef(0.0, u_ff, 0.4, step=j))
                if k - 1 < j <= k - 1 + codec.REF_SLOTS:
                    sent[j] = u_ff
        for f in b.poll(tk):
            if isinstance(f, codec.CtrlStatus):
                assert f.steps == k and f.ref_step is not None and f.ref_step <= k
                own += f.ref_step == k
                late += f.ref_step != k
                assert (f.ref_step == k) == (k in sent)
    assert own > 60 and late > 20 and b.py.state == codec.RigState.ARMED
    b.close()
