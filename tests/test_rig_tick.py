"""The host loop's slot policy on a virtual clock: a late period acts at once, skips only the
whole periods it missed, and the next deadline is one period after it (no wait, no burst); the
telemetry lock moves the grid toward half a period after a frame by ``PLL_GAIN`` of the error."""

from __future__ import annotations

import pytest

from twin.rig.host.clock import PLL_GAIN, DeadlineClock

TS = 0.02


class VirtualTime:
    def __init__(self) -> None:
        self.t = 100.0
        self.slept = 0.0

    def now(self) -> float:
        self.t += 1e-7  # a busy-wait must see time advance
        return self.t

    def sleep(self, s: float) -> None:
        self.slept += s
        self.t += s


def _clock() -> tuple[DeadlineClock, VirtualTime]:
    vt = VirtualTime()
    clock = DeadlineClock(TS, now=vt.now, sleep=vt.sleep)
    clock.anchor(vt.t + 0.5 * TS)  # the first deadline one period from now
    return clock, vt


def test_on_time_periods_wait_for_their_slot() -> None:
    clock, vt = _clock()
    t0 = vt.t
    for k in range(1, 4):
        clock.wait()
        assert vt.t == pytest.approx(t0 + TS * k, abs=1e-5)
    assert clock.overruns == clock.skipped_slots == 0
    assert len(clock.lateness) == 3 and max(clock.lateness) < 1e-5


def test_a_late_period_acts_at_once_and_reanchors() -> None:
    clock, vt = _clock()
    clock.wait()  # slot 1 on time
    sent = vt.t
    vt.t += TS + 0.061  # the work of the next period overran its slot by 61 ms
    slept = vt.slept
    clock.wait()
    assert vt.slept == slept  # no wait: the command goes out now
    gap = vt.t - sent
    assert gap == pytest.approx(0.081, abs=1e-5)  # the hiccup only (was 0.100: the next slot)
    assert clock.overruns == 1 and clock.skipped_slots == 3  # 61 ms = 3 whole periods
    assert clock.lateness[-1] == pytest.approx(0.001, abs=1e-5)
    late = vt.t
    clock.wait()  # the next deadline is one period after the late one
    assert vt.t == pytest.approx(late + TS, abs=1e-5)


def test_the_telemetry_lock_removes_a_fraction_of_the_phase_error() -> None:
    clock, _ = _clock()
    clock.wait()
    deadline = clock.t0 + clock.k * TS
    # a frame 0.3 periods before the deadline (wanted: 0.5): the grid should be 0.2 periods
    # later; it moves by PLL_GAIN of that
    t0 = clock.t0
    clock.lock_to(deadline - 0.3 * TS)
    assert clock.t0 - t0 == pytest.approx(PLL_GAIN * 0.2 * TS, rel=1e-9)
    # a frame 0.2 periods after the deadline: the nearest grid half a period after it is
    # 0.3 periods earlier than now (not 0.7 later); the grid moves by PLL_GAIN of that
    t0 = clock.t0
    deadline = clock.t0 + clock.k * TS
    clock.lock_to(deadline + 0.2 * TS)
    assert clock.t0 - t0 == pytest.approx(-PLL_GAIN * 0.3 * TS, rel=1e-9)
