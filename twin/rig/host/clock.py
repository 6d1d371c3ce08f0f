"""The host loop's deadlines: absolute times t0 + k*Ts on a monotonic clock, never drifting.

A wait that comes after its deadline is an overrun: it returns at once, the whole periods it
missed are skipped (never burst) and the grid is re-anchored at that moment, so a hiccup costs
the board's watchdog no more than the hiccup itself. ``lock_to`` pulls the grid loosely toward
the board's telemetry so each deadline falls ``phase`` (default half) of a period after a
frame. The time source is injected (``now``, ``sleep``): the rig plant uses
``time.perf_counter`` and ``time.sleep``; a test a virtual clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable

SPIN_S = 0.0008  # final stretch before a deadline is busy-waited: sleep() wakes up late
PLL_GAIN = 0.02  # fraction of the phase error to the telemetry removed per frame [-]


class DeadlineClock:
    """Deadlines every ``period_s`` [s]; counts overruns, skipped slots and the lateness [s]."""

    def __init__(
        self,
        period_s: float,
        now: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        phase: float = 0.5,
    ) -> None:
        self.period_s = float(period_s)
        self.phase = float(phase)  # deadlines fall this fraction of a period after a frame
        self._now = now
        self._sleep = sleep
        self.t0 = now()
        self.k = 0
        self.lateness: list[float] = []  # per wait: how late it returned [s]
        self.overruns = 0
        self.skipped_slots = 0

    def anchor(self, ref_s: float) -> None:
        """Restart the grid: the first deadline ``phase`` of a period after ``ref_s`` (a frame
        came)."""
        self.t0 = ref_s - (1.0 - self.phase) * self.period_s
        self.k = 0

    def clear_counts(self) -> None:
        self.lateness.clear()
        self.overruns = self.skipped_slots = 0

    def wait(self) -> None:
        """Return at the next deadline (busy-waiting its last ``SPIN_S``), or at once if late."""
        ts = self.period_s
        self.k += 1
        deadline = self.t0 + self.k * ts
        now = self._now()
        if now > deadline:
            # Late: act now instead of waiting for the next free slot (every millisecond waited
            # is a millisecond less of the board's watchdog); the whole periods missed are
            # skipped and the grid is re-anchored here (the telemetry lock pulls it back).
            self.overruns += 1
            skip = int((now - deadline) / ts)
            self.skipped_slots += skip
            self.k += skip
            self.lateness.append(now - deadline - skip * ts)
            self.t0 = now - self.k * ts
            return
        left = deadline - now - SPIN_S
        if left > 0:
            self._sleep(left)
        while self._now() < deadline:
            pass
        self.lateness.append(self._now() - deadline)

    def lock_to(self, received_s: float) -> None:
        """Nudge the grid toward ``phase`` of a period after a frame received at
        ``received_s``."""
        ts = self.period_s
        deadline = self.t0 + self.k * ts
        err = (deadline - received_s) - self.phase * ts
        err = (err + 0.5 * ts) % ts - 0.5 * ts
        self.t0 -= PLL_GAIN * err
