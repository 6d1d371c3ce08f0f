"""``RigPlant``: the serial rig behind the ``twin.plant.Plant`` interface.

``advance()`` sleeps to absolute ``perf_counter`` deadlines t0 + k*Ts (no drift); a call that
comes after its deadline is an overrun and the loop jumps to the next future slot (missed slots are
skipped, never burst). The deadline grid is phase-locked loosely to the board's telemetry so each
wake-up falls half a period after a telemetry frame. Every period the current command is sent again,
which feeds the board's watchdog.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np

from twin.plant import Command, CommandMode, InitialState, Measurement, PlantError, ValveState
from twin.rig import RigError
from twin.rig.codec import Fault, RigState, describe_faults
from twin.rig.driver import RigDriver, RigInfo, RigSample, connect
from twin.rig.session import StreamingCsvLog, abort_reason

SPIN_S = 0.0008  # final stretch before a deadline is busy-waited: sleep() wakes up late
PLL_GAIN = 0.02
LATCHED = int(Fault.WATCHDOG | Fault.PRESSURE_LIMIT | Fault.ANGLE_LIMIT)


class RigPlant:
    """Plant over a serial port (real board or ``twin emulate``); SI units throughout.

    max_missing: consecutive periods without a fresh sensor sample before ``PlantError``.
    max_lost_frames / max_bad_frames: limits on telemetry lost (sequence gaps) or corrupt.
    inflate_time_s: in ``reset`` without pressure sensors, inflation time before holding [s].
    log: if given, every measurement returned by ``reset``/``read`` is appended as it is taken,
    and ``close()`` marks the run completed, or aborted with the reason when it is called while
    an exception propagates (e.g. from a ``finally``).
    """

    n_chambers = 6
    reports_body_poses = False  # the rig measures the top plate's tilt only

    @property
    def has_pressure_sensors(self) -> bool:
        return self.info.has_pressure_sensors

    @property
    def regulates_pressure(self) -> bool:
        return self.info.has_pressure_sensors  # the board's band regulator needs the sensors

    def __init__(
        self,
        port: str,
        *,
        control_period_s: float = 0.02,
        baudrate: int = 115200,
        handshake_timeout_s: float = 4.0,
        max_missing: int = 10,
        max_lost_frames: int = 50,
        max_bad_frames: int = 50,
        inflate_time_s: float = 0.5,
        driver: RigDriver | None = None,
        log: StreamingCsvLog | None = None,
    ) -> None:
        if not 0.005 <= control_period_s <= 1.0:
            raise ValueError(f"control_period_s = {control_period_s}; allowed: 0.005..1.0 s")
        if max_missing < 1:
            raise ValueError(f"max_missing = {max_missing}; allowed: >= 1")
        self.port = port
        self.control_period_s = control_period_s
        self.max_missing = max_missing
        self.max_lost_frames = max_lost_frames
        self.max_bad_frames = max_bad_frames
        self.inflate_time_s = inflate_time_s
        self.log = log
        self.driver = driver or connect(port, baudrate, handshake_timeout_s)
        self.info: RigInfo = self.driver.info  # type: ignore[assignment]
        self._command = Command.exhaust_all()
        self._wrote = False
        self._armed = False
        self._t0 = time.perf_counter()
        self._k = 0
        self._board_t0 = 0.0
        self._last_count: int | None = None
        self._last_seq: int | None = None
        self._missing_run = 0
        self._meas: Measurement | None = None
        self._lateness: list[float] = []
        self.overruns = 0
        self.skipped_slots = 0
        self.stale_samples = 0
        self.missing_telemetry = 0
        self._closed = False

    # ---- Plant interface ----------------------------------------------------------------------
    def reset(self, initial: InitialState) -> Measurement:
        """Arm, inflate toward ``initial.held_pressure_pa``, hold ``settle_s``; t = 0 here."""
        held = np.asarray(initial.held_pressure_pa, dtype=float)
        self._armed = False
        self.driver.exhaust_all()
        self._arm_with_retry()
        self._armed = True
        self._align()
        targets = held > 0
        sensors = np.array([bool(self.info.pressure_fitted >> i & 1) for i in range(6)])
        if targets.any() and sensors[targets].all():
            # ramp the setpoints over inflate_time_s: a pressure step would make the body
            # overshoot its held bend on the way up (and may trip the board's angle limit)
            n_ramp = max(1, round(self.inflate_time_s / self.control_period_s))
            for k in range(1, n_ramp + 1):
                self._command = Command.pressures(np.where(targets, held * k / n_ramp, 0.0))
                self._run_for(self.control_period_s)
            self._run_for(initial.settle_s)
        else:
            if targets.any():
                self._command = Command.valves(np.where(targets, 1, 3))
                self._run_for(self.inflate_time_s)
            self._command = Command.valves(np.where(targets, 2, 3))
            self._run_for(initial.settle_s)
        self._lateness.clear()
        self.overruns = self.skipped_slots = self.stale_samples = self.missing_telemetry = 0
        s = self.driver.latest()
        self._board_t0 = s.board_time_s if s else 0.0
        self._meas = self._measure(s, fresh=True)
        if self.log is not None:
            self.log.append(self._meas)
        return self._meas

    def write(self, command: Command) -> None:
        """Send ``command`` now; it is repeated every period until the next ``write``."""
        self._command = command
        self._send()
        self._wrote = True

    def advance(self) -> None:
        """Sleep until the next deadline, then take the newest telemetry (fresh or held)."""
        if not self._wrote:
            self._send()
        self._wrote = False
        self._tick()
        self._take_sample()
        if self.log is not None:
            self.log.append(self._meas)  # type: ignore[arg-type]

    def read(self) -> Measurement:
        if self._meas is None:
            raise PlantError(f"rig at {self.port}: read() before reset()")
        return self._meas

    def close(self) -> None:
        """Exhaust all (best effort), disarm and close the port; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self.driver.exhaust_all()
        except Exception:  # best effort: the link may be gone; the board's watchdog remains
            pass
        try:
            self.driver.disarm()
        except Exception:
            pass
        self.driver.close()
        if self.log is not None:
            exc = sys.exc_info()[1]  # set when close() runs in a finally during an exception
            summary = self.summary()
            if exc is not None:
                self.log.abort(abort_reason(exc), summary=summary)
            else:
                self.log.complete(summary=summary)

    # ---- extras -------------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """Loop and link statistics since ``reset`` (lateness in seconds)."""
        lat = np.array(self._lateness) if self._lateness else np.zeros(1)
        return {
            "periods": len(self._lateness),
            "overruns": self.overruns,
            "skipped_slots": self.skipped_slots,
            "lost_frames": self.driver.lost_frames,
            "bad_frames": self.driver.bad_frames,
            "stale_samples": self.stale_samples,
            "missing_telemetry": self.missing_telemetry,
            "lateness_median_s": float(np.median(lat)),
            "lateness_p99_s": float(np.percentile(lat, 99)),
            "lateness_max_s": float(lat.max()),
        }

    # ---- internals ----------------------------------------------------------------------------
    def _arm_with_retry(self, timeout_s: float = 1.0) -> None:
        deadline = time.perf_counter() + timeout_s
        while True:
            try:
                self.driver.arm()
                return
            except RigError as exc:
                if "SENSOR_LINK_DOWN" not in str(exc) or time.perf_counter() > deadline:
                    raise
                time.sleep(0.05)

    def _align(self) -> None:
        s = self.driver.wait_telemetry(self.driver.telemetry_count, 4 * self.control_period_s)
        ref = s.received_s if s else time.perf_counter()
        self._t0 = ref + 0.5 * self.control_period_s
        self._k = 0

    def _run_for(self, seconds: float) -> None:
        for _ in range(max(0, round(seconds / self.control_period_s))):
            self._send()
            self._tick()
            self._take_sample()

    def _send(self) -> None:
        c = self._command
        try:
            if c.mode is CommandMode.PRESSURE:
                self.driver.set_pressures([float(v) for v in c.values])
            else:
                self.driver.set_valves([int(v) for v in c.values])
        except RigError:
            self._raise_if_board_fault()
            raise

    def _raise_if_board_fault(self) -> None:
        """A command refused because a fault latched: say which fault, not only the refusal."""
        s = self.driver.latest()
        if s is not None and (s.state == RigState.FAULT or s.faults & LATCHED):
            raise PlantError(
                f"rig at {self.port}: {describe_faults(s.faults)} (fault flags"
                f" 0x{s.faults:02X}); the board exhausted all valves"
            ) from None

    def _tick(self) -> None:
        ts = self.control_period_s
        self._k += 1
        deadline = self._t0 + self._k * ts
        now = time.perf_counter()
        if now > deadline:
            self.overruns += 1
            skip = int((now - deadline) / ts) + 1
            self.skipped_slots += skip
            self._k += skip
            deadline = self._t0 + self._k * ts
        left = deadline - now - SPIN_S
        if left > 0:
            time.sleep(left)
        while time.perf_counter() < deadline:
            pass
        self._lateness.append(time.perf_counter() - deadline)

    def _take_sample(self) -> None:
        try:
            self.driver.check_link()
        except RigError:
            self._raise_if_board_fault()
            raise
        s = self.driver.latest()
        drv = self.driver
        if drv.lost_frames > self.max_lost_frames:
            raise PlantError(f"rig at {self.port}: {drv.lost_frames} telemetry frames lost;"
                             f" allowed: {self.max_lost_frames}")  # fmt: skip
        if drv.bad_frames > self.max_bad_frames:
            raise PlantError(f"rig at {self.port}: {drv.bad_frames} corrupt frames received;"
                             f" allowed: {self.max_bad_frames}")  # fmt: skip
        if s is not None and self._armed:
            if s.state == RigState.FAULT or s.faults & LATCHED:
                raise PlantError(
                    f"rig at {self.port}: {describe_faults(s.faults)} (fault flags"
                    f" 0x{s.faults:02X}); the board exhausted all valves"
                )
            if s.state != RigState.ARMED:
                raise PlantError(f"rig at {self.port}: board is no longer armed (state {s.state})")
        new_frame = s is not None and s.seq != self._last_seq
        fresh = new_frame and s.sample_count != self._last_count
        if new_frame:
            self._pll(s)
        if s is not None:
            self._last_seq = s.seq
            self._last_count = s.sample_count
        if not new_frame:
            self.missing_telemetry += 1
        if not fresh:
            self.stale_samples += 1
            self._missing_run += 1
            if self._missing_run > self.max_missing:
                why = "telemetry" if not new_frame else "orientation samples"
                raise PlantError(
                    f"rig at {self.port}: {self._missing_run} consecutive periods without fresh"
                    f" {why}; allowed: {self.max_missing} (max_missing)"
                )
        else:
            self._missing_run = 0
        self._meas = self._measure(s, fresh)

    def _pll(self, s: RigSample) -> None:
        ts = self.control_period_s
        deadline = self._t0 + self._k * ts
        err = (deadline - s.received_s) - 0.5 * ts
        err = (err + 0.5 * ts) % ts - 0.5 * ts
        self._t0 -= PLL_GAIN * err

    def _measure(self, s: RigSample | None, fresh: bool) -> Measurement:
        if s is None:
            return Measurement(0.0, 0.0, 0.0, np.full(6, np.nan), np.full(6, 3, np.int8), False)
        return Measurement(
            t_s=s.board_time_s - self._board_t0,
            angle_rad=s.angle_rad,
            direction_rad=s.direction_rad,
            pressure_pa=s.pressure_pa.copy(),
            valve_state=np.array(s.valves, dtype=np.int8),
            fresh=fresh,
            sample_age_s=0.0 if math.isnan(s.sample_age_s) else s.sample_age_s,
            faults=s.faults,
            extras={
                "board_time_s": s.board_time_s,
                "seq": s.seq,
                "state": s.state,
                "rx_bad_frames": s.rx_bad_frames,
                "sensor_bad_lines": s.sensor_bad_lines,
            },
        )


__all__ = ["RigPlant", "ValveState"]
