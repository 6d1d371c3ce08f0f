"""The host loop's slot policy on a virtual clock: a late period acts at once, skips only the
whole periods it missed, and the next deadline is one period after it (no wait, no burst)."""

from __future__ import annotations

import pytest

import twin.rig.host.plant as rig_plant
from twin.rig.host.plant import RigPlant


class Clock:
    def __init__(self) -> None:
        self.t = 100.0
        self.slept = 0.0

    def perf_counter(self) -> float:
        self.t += 1e-7  # a busy-wait must see time advance
        return self.t

    def sleep(self, s: float) -> None:
        self.slept += s
        self.t += s


def _loop(monkeypatch: pytest.MonkeyPatch) -> tuple[RigPlant, Clock]:
    clock = Clock()
    monkeypatch.setattr(rig_plant.time, "perf_counter", clock.perf_counter)
    monkeypatch.setattr(rig_plant.time, "sleep", clock.sleep)
    plant = RigPlant.__new__(RigPlant)  # the slot logic alone, no port
    plant.control_period_s = 0.02
    plant._t0, plant._k, plant._lateness = clock.t, 0, []
    plant.overruns = plant.skipped_slots = 0
    return plant, clock


def test_on_time_periods_wait_for_their_slot(monkeypatch: pytest.MonkeyPatch) -> None:
    plant, clock = _loop(monkeypatch)
    t0 = clock.t
    for k in range(1, 4):
        plant._tick()
        assert clock.t == pytest.approx(t0 + 0.02 * k, abs=1e-5)
    assert plant.overruns == plant.skipped_slots == 0


def test_a_late_period_acts_at_once_and_reanchors(monkeypatch: pytest.MonkeyPatch) -> None:
    plant, clock = _loop(monkeypatch)
    plant._tick()  # slot 1 on time
    sent = clock.t
    clock.t += 0.02 + 0.061  # the work of the next period overran its slot by 61 ms
    slept = clock.slept
    plant._tick()
    assert clock.slept == slept  # no wait: the command goes out now
    gap = clock.t - sent
    assert gap == pytest.approx(0.081, abs=1e-5)  # the hiccup only (was 0.100: the next slot)
    assert plant.overruns == 1 and plant.skipped_slots == 3  # 61 ms = 3 whole periods
    assert plant._lateness[-1] == pytest.approx(0.001, abs=1e-5)
    late = clock.t
    plant._tick()  # the next deadline is one period after the late one
    assert clock.t == pytest.approx(late + 0.02, abs=1e-5)
