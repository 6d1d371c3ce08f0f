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
from typing import Any

from twin.rig import RigError

SPIN_S = 0.0008  # final stretch before a deadline is busy-waited: sleep() wakes up late
PLL_GAIN = 0.02  # fraction of the phase error to the telemetry removed per frame [-]
# FrameClock: the wall time it waits for the board's next frame before acting on the held
# sample. An emulator on a loaded machine stalls for 100-300 ms (a slip) with its board time
# frozen, watchdog included: a host that went on after 3 periods (60 ms, until 2026-12-22) ran
# steps on a stale sample, out of step with the board (worn 3, a 116 ms stall 0.1 s after the
# release: SMC b=25 16.6 / 23.8 deg against the twin's 9.5 / 16.3). A board that runs on and
# loses frames sends the next one a period later; five lost in a row trip its watchdog.
FRAME_TIMEOUT_S = 1.0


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


class FrameClock:
    """The host's periods paced by the board's telemetry frames, not the wall clock: each
    ``wait`` returns ``phase`` of a board period after the board's next frame, that fraction
    taken in the board's time (the wall time of a board period measured from the frames'
    board_time_s and received_s). On a real rig (board time = wall time) the host acts as with
    ``DeadlineClock`` locked to the frames; behind an emulator slower than real time (a loaded
    machine) each host period is one board period and the host's tick costs what it costs on
    the rig, where a wall-clock grid would see stale and skipped frames; an emulator that
    stalls is waited for (``timeout_s``, ``FRAME_TIMEOUT_S``). ``frames``: the
    driver (``telemetry_count``, ``latest()``, ``wait_telemetry``). Same interface as
    ``DeadlineClock`` (``lock_to`` and ``anchor`` do nothing: the frames are the grid).
    """

    def __init__(self, period_s: float, frames: Any, phase: float = 0.5,
                 timeout_s: float = FRAME_TIMEOUT_S) -> None:  # fmt: skip
        self.period_s = float(period_s)
        self.phase = float(phase)
        self.t0, self.k = time.perf_counter(), 0
        self.lateness: list[float] = []
        self.overruns = self.skipped_slots = 0
        self.wall_per_board = 1.0  # [s/s], smoothed over the frames
        self._frames = frames
        self._timeout = float(timeout_s)
        self._seq: int | None = None
        self._prev: tuple[float, float] | None = None  # (received_s, board_time_s)

    def anchor(self, ref_s: float) -> None:
        pass

    def lock_to(self, received_s: float) -> None:
        pass

    def clear_counts(self) -> None:
        self.lateness.clear()
        self.overruns = self.skipped_slots = 0

    def wait(self) -> None:
        """Return ``phase`` of a board period after the next frame (or after the timeout)."""
        self.k += 1
        drv, end = self._frames, time.perf_counter() + self._timeout
        while True:
            n = drv.telemetry_count
            s = drv.latest()
            if s is not None and s.seq != self._seq:
                break
            left = end - time.perf_counter()
            if left <= 0.0 or drv.wait_telemetry(n, left) is None:
                self.overruns += 1  # no frame: act now, on the held sample
                self.lateness.append(0.0)
                return
        self._seq = s.seq
        if self._prev is not None:
            dw, db = s.received_s - self._prev[0], s.board_time_s - self._prev[1]
            if db > 0.0 and dw > 0.0:
                ratio = min(max(dw / db, 0.2), 5.0)
                self.wall_per_board += 0.1 * (ratio - self.wall_per_board)
        self._prev = (s.received_s, s.board_time_s)
        target = s.received_s + self.phase * self.period_s * self.wall_per_board
        left = target - time.perf_counter() - SPIN_S
        if left > 0:
            time.sleep(left)
        while time.perf_counter() < target:
            pass
        self.lateness.append(time.perf_counter() - target)


def make_clock(
    period_s: float, frames: Any, tick_phase: float = 0.5, pace: str = "wall"
) -> DeadlineClock | FrameClock:
    """The rig host's clock: ``pace`` "wall" a ``DeadlineClock`` locked to the frames (a real
    rig), "board" a ``FrameClock`` (each period at the board's next frame, the tick in the
    board's time: ``twin rehearse``'s emulator, which may run behind real time). One-line
    ``RigError`` for a bad value."""
    if not 0.0 < tick_phase < 1.0:
        raise RigError(f"--tick-phase = {tick_phase!r}; allowed: 0 < phase < 1 (of a period)")
    if pace not in ("wall", "board"):
        raise RigError(f"--pace = {pace!r}; allowed: wall, board")
    if pace == "board":
        return FrameClock(period_s, frames, phase=tick_phase)
    return DeadlineClock(period_s, phase=tick_phase)
