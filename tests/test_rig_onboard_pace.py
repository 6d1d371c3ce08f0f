"""The host paced by the board's frames: ``OnBoardRun.wait_step`` (while the board runs the
controller) and ``FrameClock`` (``--pace board``, twin rehearse's default).

A fake driver delivers telemetry frames as a board slower or faster than the host's clock
would (the emulator on a loaded machine; a board whose crystal runs fast): each wait returns at
the next frame, never twice for one frame nor skipping one, re-anchors the plant's deadline grid
a period after it, and gives up after ``PACE_TIMEOUT`` periods when frames stop (the sample is
then stale and the reference is sent again).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import pytest

from twin.rig import RigError
from twin.rig.host import onboard
from twin.rig.host.clock import DeadlineClock, FrameClock, make_clock
from twin.rig.host.onboard import OnBoardRun


@dataclass
class Frame:
    seq: int
    received_s: float


class FakeDriver:
    """Frames 1..n, each released by ``deliver`` (as the reader thread would)."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.telemetry_count = 0
        self.frame: Frame | None = None
        self.t = 100.0

    def deliver(self) -> None:
        with self.cond:
            self.telemetry_count += 1
            self.t += 0.035  # a board period of 35 ms wall time (0.57 of real time)
            self.frame = Frame(self.telemetry_count, self.t)
            self.cond.notify_all()

    def latest(self) -> Frame | None:
        with self.cond:
            return self.frame

    def wait_telemetry(self, newer_than: int, timeout_s: float) -> Frame | None:
        with self.cond:
            self.cond.wait_for(lambda: self.telemetry_count > newer_than, timeout_s)
            return self.frame if self.telemetry_count > newer_than else None


class FakePlant:
    def __init__(self) -> None:
        self.driver = FakeDriver()
        self.clock = DeadlineClock(0.005)


def run_with(plant: FakePlant) -> OnBoardRun:
    run = OnBoardRun.__new__(OnBoardRun)  # only what wait_step needs: no board behind it
    run.plant, run.dt, run._frame_seq = plant, 0.005, None  # type: ignore[assignment]
    return run


def test_each_wait_returns_at_the_next_frame_and_anchors_the_grid() -> None:
    plant = FakePlant()
    run = run_with(plant)
    seen = []
    for k in range(1, 6):
        # the frame may come before the host waits (it computed long) or while it waits
        if k % 2:
            plant.driver.deliver()
            run.wait_step()
        else:
            timer = threading.Timer(0.002, plant.driver.deliver)
            timer.start()
            run.wait_step()
            timer.join()
        frame = plant.driver.latest()
        assert frame is not None and frame.seq == k  # this frame, not an older or a later one
        seen.append(frame.seq)
        run._frame_seq = frame.seq  # what command(m) records for the sample it was given
        # the grid resumes: its next deadline tick_phase (0.5) of a period after the NEXT frame
        assert abs(plant.clock.t0 + plant.clock.period_s - (frame.received_s + 1.5 * 0.005)) < 1e-12
        assert plant.clock.k == 0
    assert seen == [1, 2, 3, 4, 5]


def test_a_wait_without_frames_gives_up_after_the_timeout() -> None:
    plant = FakePlant()
    run = run_with(plant)
    plant.driver.deliver()
    run._frame_seq = 1  # frame 1 already used: nothing new comes
    t0 = plant.clock.t0
    run.wait_step()  # returns (after PACE_TIMEOUT periods of 5 ms) with the same frame
    frame = plant.driver.latest()
    assert frame is not None and frame.seq == 1
    assert plant.clock.t0 == t0  # no frame: the grid is left alone
    assert onboard.PACE_TIMEOUT >= 2.0  # longer than a period's jitter, shorter than the watchdog


@dataclass
class BoardFrame:
    seq: int
    received_s: float
    board_time_s: float


class FramesDriver(FakeDriver):
    """Frames every 20 ms of board time, received every 35 ms of wall time, in the past (so the
    clock never sleeps here: the test measures which frame each wait took, not time)."""

    def deliver(self) -> None:
        with self.cond:
            self.telemetry_count += 1
            k = self.telemetry_count
            now = time.perf_counter()
            self.frame = BoardFrame(k, now - 10.0 + 0.035 * k, 0.02 * k)  # type: ignore[assignment]
            self.cond.notify_all()


def test_frame_clock_takes_each_frame_once_and_learns_the_board_rate() -> None:
    drv = FramesDriver()
    clock = make_clock(0.02, drv, tick_phase=0.5, pace="board")
    assert isinstance(clock, FrameClock)
    taken = []
    for _ in range(40):
        drv.deliver()
        clock.wait()
        taken.append(drv.latest().seq)  # type: ignore[union-attr]
    assert taken == list(range(1, 41)) and clock.overruns == 0
    assert clock.wall_per_board == pytest.approx(1.75, rel=0.02)  # 35 ms wall per 20 ms board
    clock.wait()  # no new frame: gives up after the timeout (FRAME_TIMEOUT_S), counted
    assert clock.overruns == 1 and clock.k == 41


def test_frame_clock_waits_out_an_emulator_stall() -> None:
    """An emulator that stalls (its board time frozen: a loaded machine; worn 3's host SMC ran
    two steps on a stale sample after a 116 ms stall) is waited for: the next wait returns with
    the next frame, no step on the held sample. 3 periods of 20 ms were the old timeout."""
    drv = FramesDriver()
    clock = FrameClock(0.02, drv, phase=0.01, timeout_s=1.0)
    drv.deliver()
    clock.wait()
    stall = threading.Timer(0.15, drv.deliver)  # 7.5 periods of wall time without a frame
    stall.start()
    clock.wait()
    stall.join()
    assert drv.latest().seq == 2 and clock.overruns == 0  # type: ignore[union-attr]
    short = FrameClock(0.02, drv, phase=0.01, timeout_s=0.06)  # the old 3 periods
    short.wait()
    late = threading.Timer(0.15, drv.deliver)
    late.start()
    short.wait()  # gave up before the frame: a step on the held sample
    late.join()
    assert short.overruns == 1


def test_pace_and_tick_phase_are_checked_in_one_line() -> None:
    with pytest.raises(RigError, match=r"--pace = 'fast'; allowed: wall, board"):
        make_clock(0.02, FakeDriver(), 0.5, "fast")
    with pytest.raises(RigError, match=r"--tick-phase = 1.0; allowed"):
        make_clock(0.02, FakeDriver(), 1.0, "board")
    assert isinstance(make_clock(0.02, FakeDriver()), DeadlineClock)
