"""The safety state machine (twin.rig.board.core, mirror of rig_core.cpp) on a simulated clock."""

from __future__ import annotations

from twin.rig.board.core import RigCore, format_sensor_line
from twin.rig.protocol import codec
from twin.rig.protocol.codec import Fault, RigState
from twin.rig.protocol.framing import Deframer


class Board:
    def __init__(self, **caps: int) -> None:
        self.t = 1_000_000
        self.out = Deframer()
        self.msgs: list[codec.Message] = []
        self.core = RigCore(codec.Caps(**caps), self.t, self._rx)
        self.seq = 0

    def _rx(self, data: bytes) -> None:
        for p in self.out.feed(data):
            self.msgs.append(codec.decode(p)[1])

    def send(self, msg: codec.Message) -> None:
        self.core.on_host_bytes(codec.encode_frame(msg, self.seq), self.t)
        self.seq += 1

    def sensor(self, angle_deg: float = 1.0) -> None:
        self.core.on_sensor_bytes(format_sensor_line(angle_deg, 0.0), self.t)

    def run_ms(self, ms: int, sensor: bool = True, feed: codec.Message | None = None) -> None:
        for _ in range(ms):
            self.t += 1000
            if sensor and self.t % 20000 == 0:
                self.sensor()
            if feed is not None and self.t % 20000 == 0:
                self.send(feed)
            self.core.poll(self.t)

    def last(self, cls: type) -> codec.Message:
        return [m for m in self.msgs if isinstance(m, cls)][-1]


def test_boot_is_safe_and_arming_needs_sensor() -> None:
    b = Board()
    assert b.core.valves == [3] * 6 and b.core.state == RigState.DISARMED
    b.send(codec.Arm())
    assert b.last(codec.Error).code == codec.ErrorCode.SENSOR_LINK_DOWN
    b.sensor()
    b.send(codec.Arm())
    assert b.core.state == RigState.ARMED and isinstance(b.msgs[-1], codec.Ack)


def test_watchdog_trips_at_100ms_and_latches() -> None:
    b = Board()
    b.sensor()
    b.send(codec.Arm())
    b.send(codec.SetValves((1,) * 6))
    b.run_ms(100)
    assert b.core.state == RigState.ARMED and b.core.valves == [1] * 6
    b.run_ms(1)
    assert b.core.state == RigState.FAULT and b.core.valves == [3] * 6
    assert b.last(codec.Telemetry).faults & Fault.WATCHDOG
    b.send(codec.SetValves((1,) * 6))
    assert b.last(codec.Error).code == codec.ErrorCode.FAULT_LATCHED
    assert b.core.valves == [3] * 6
    b.send(codec.Arm())
    assert b.core.state == RigState.ARMED and b.core.faults == 0


def test_commands_every_period_keep_it_armed() -> None:
    b = Board()
    b.sensor()
    b.send(codec.Arm())
    b.run_ms(1000, feed=codec.SetValves((2,) * 6))
    assert b.core.state == RigState.ARMED and b.core.valves == [2] * 6
    tele = [m for m in b.msgs if isinstance(m, codec.Telemetry)]
    assert 49 <= len(tele) <= 51  # one per 20 ms


def test_sensor_silence_trips_link_after_200ms() -> None:
    b = Board()
    b.sensor()
    b.send(codec.Arm())
    b.run_ms(200, sensor=False, feed=codec.SetValves((2,) * 6))
    assert b.core.state == RigState.ARMED
    b.run_ms(2, sensor=False, feed=codec.SetValves((2,) * 6))
    assert b.core.state == RigState.FAULT and b.core.faults & Fault.SENSOR_LINK


def test_angle_and_pressure_limits() -> None:
    b = Board(angle_limit_cdeg=1000, pressure_fitted=0x01, max_pressure_dapa=2000)
    b.sensor(5.0)
    b.send(codec.Arm())
    b.sensor(10.5)
    b.core.poll(b.t)
    assert b.core.state == RigState.FAULT and b.core.faults == Fault.ANGLE_LIMIT
    b.send(codec.Arm())
    assert b.last(codec.Error).code == codec.ErrorCode.LIMIT_ACTIVE
    b.sensor(2.0)
    b.send(codec.Arm())
    b.core.set_pressure_dapa(0, 2001)
    b.core.poll(b.t)
    assert b.core.faults == Fault.PRESSURE_LIMIT and b.core.valves == [3] * 6


def test_pressure_regulator_and_refusals() -> None:
    b = Board(pressure_fitted=0x01)
    b.sensor()
    b.send(codec.Arm())
    b.send(codec.SetPressures((0, 100, 0, 0, 0, 0)))
    assert b.last(codec.Error).code == codec.ErrorCode.NO_PRESSURE_SENSOR
    b.send(codec.SetPressures((9000, 0, 0, 0, 0, 0)))
    assert b.last(codec.Error).code == codec.ErrorCode.SETPOINT_OUT_OF_RANGE
    b.send(codec.SetPressures((1500, 0, 0, 0, 0, 0)))
    assert b.core.valves[0] == 1  # 15 kPa below the setpoint: inflate
    # 1 ms after the command, still in the 5 ms dead time: no flow yet, so the inflow up to the
    # landing of a close sent now is 1 ms of flow, 4000 * 1000 / (5000 + 500) = 727 (10 Pa)
    b.t += 1000
    b.core.set_pressure_dapa(0, 0)
    b.core.poll(b.t)
    assert b.core.valves[0] == 1
    b.t += 5000  # the flow runs: 1000 (10 Pa) plus 5 ms more of it, (4000 - 1000) * 5000 /
    b.core.set_pressure_dapa(0, 1000)  # (5000 + 2500) = 2000: 3000 > 1500, close now
    b.core.poll(b.t)
    assert b.core.valves[0] == 2
    b.t += 1000  # the close is in flight: the pressure still rises, the valve waits
    b.core.set_pressure_dapa(0, 1900)
    b.core.poll(b.t)
    assert b.core.valves[0] == 2
    b.t += 5000  # landed, above setpoint + band (200): exhaust
    b.core.poll(b.t)
    assert b.core.valves[0] == 3
    b.t += 6000
    b.core.set_pressure_dapa(0, 1600)  # within the band once its exhaust is predicted
    b.core.poll(b.t)
    assert b.core.valves[0] == 2


def test_bad_frames_counted_and_reported() -> None:
    b = Board()
    b.core.on_host_bytes(b"\x00\x05\x01\x02\x00\x00garbage\x00", b.t)
    b.run_ms(20)
    assert b.last(codec.Telemetry).rx_bad_frames == 2
