"""``RigPlant``: the serial rig behind the ``twin.plant.Plant`` interface.

``advance()`` waits for the next absolute deadline of a ``DeadlineClock`` (``twin.rig.host.clock``:
no drift; a late period acts at once and skips only the whole periods it missed), phase-locked
loosely to the board's telemetry (``tick_phase`` of a period after a frame, default half); while
the board runs the controller, for the board's next frame instead (``OnBoardRun.wait_step``).
Every period the current command is sent again, which feeds the board's watchdog.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from collections import deque
from typing import Any

import numpy as np

from twin.plant import Command, CommandMode, InitialState, Measurement, PlantError, ValveState
from twin.rig import RigError
from twin.rig.host.clock import make_clock
from twin.rig.host.driver import RigDriver, RigInfo, RigSample, connect
from twin.rig.host.onboard import OnBoardRun
from twin.rig.host.session import StreamingCsvLog, abort_reason
from twin.rig.protocol.codec import CtrlRef, CtrlStart, Fault, RigState, describe_faults
from twin.rig.realtime import RealtimeGrant, enter_realtime

LATCHED = int(Fault.WATCHDOG | Fault.PRESSURE_LIMIT | Fault.ANGLE_LIMIT)


class RigPlant:
    """Plant over a serial port (real board or ``twin emulate``); SI units throughout.

    max_missing: consecutive periods without a fresh sensor sample before ``PlantError``.
    max_lost_frames / max_bad_frames: telemetry frames lost (sequence gaps) or corrupt allowed
    within any ``error_window_s`` (a rate, not a lifetime count: a long run on a slightly noisy
    cable is not aborted for errors that were spread over minutes).
    inflate_time_s: in ``reset`` without pressure sensors, inflation time before holding [s].
    arm_tries / end_tries: ARM, and EXHAUST_ALL / DISARM at the end, are resent up to this
    many times when no reply comes (all three are idempotent).
    realtime: ask for SCHED_FIFO / nice, locked memory and a frozen GC before ARM (one line on
    stderr says what was granted).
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
        return self.info.has_pressure_sensors  # the board's pressure regulator needs the sensors

    def __init__(
        self,
        port: str,
        *,
        control_period_s: float = 0.02,
        baudrate: int = 115200,
        handshake_timeout_s: float = 4.0,
        max_missing: int = 10,
        max_lost_frames: int = 25,
        max_bad_frames: int = 25,
        error_window_s: float = 2.0,
        inflate_time_s: float = 0.5,
        arm_tries: int = 3,
        end_tries: int = 5,
        realtime: bool = True,
        driver: RigDriver | None = None,
        log: StreamingCsvLog | None = None,
        tick_phase: float = 0.5,
        pace: str = "wall",
    ) -> None:
        if not 0.005 <= control_period_s <= 1.0:
            raise ValueError(f"control_period_s = {control_period_s}; allowed: 0.005..1.0 s")
        if max_missing < 1:
            raise ValueError(f"max_missing = {max_missing}; allowed: >= 1")
        if not control_period_s <= error_window_s <= 600.0:
            raise ValueError(f"error_window_s = {error_window_s}; allowed: control period..600 s")
        for name, v in (("max_lost_frames", max_lost_frames), ("max_bad_frames", max_bad_frames),
                        ("arm_tries", arm_tries), ("end_tries", end_tries)):  # fmt: skip
            if v < 1:
                raise ValueError(f"{name} = {v}; allowed: >= 1")
        self.port, self.control_period_s = port, control_period_s
        self.max_missing = max_missing
        self.max_lost_frames, self.max_bad_frames = max_lost_frames, max_bad_frames
        self.error_window_s, self.inflate_time_s = error_window_s, inflate_time_s
        self.arm_tries, self.end_tries = arm_tries, end_tries
        self.realtime = realtime
        self.log = log
        self.driver = driver or connect(port, baudrate, handshake_timeout_s)
        self.info: RigInfo = self.driver.info  # type: ignore[assignment]
        self._command = Command.exhaust_all()
        self._wrote = False
        self._armed = False
        # the host acts tick_phase of a period after each telemetry frame (clock.make_clock)
        self.clock = make_clock(control_period_s, self.driver, tick_phase, pace)
        self._board_t0 = 0.0
        self._last_count: int | None = None
        self._last_seq: int | None = None
        self._frame_tick = 0.0  # host time of the tick that took the newest telemetry frame
        self._missing_run = 0
        self._meas: Measurement | None = None
        self._errors: deque[tuple[float, int, int]] = deque([(time.perf_counter(), 0, 0)])
        self._last_tx: float | None = None
        self._gaps: list[float] = []
        self._worst_gap = (0.0, 0.0)  # (gap s, perf_counter at its end): to find it in a trace
        self._rt: RealtimeGrant | None = None
        self.end_sequence: dict[str, Any] | None = None
        self.stale_samples = 0
        self.missing_telemetry = 0
        self._closed = False
        self._onboard_msg: CtrlRef | None = None  # set: the board's controller runs (CTRL_REF)
        self._board_run: OnBoardRun | None = None  # the last one made (its counts in summary)

    # ---- Plant interface ----------------------------------------------------------------------
    def reset(self, initial: InitialState) -> Measurement:
        """Arm, inflate toward ``initial.held_pressure_pa``, hold ``settle_s``; t = 0 here."""
        held = np.asarray(initial.held_pressure_pa, dtype=float)
        self._armed = False
        self._onboard_msg = None
        if self._rt is None:  # everything slow happens before ARM: GC, page locking
            tids = self.driver.reader_thread_ids()
            self._rt = enter_realtime(f"rig host {self.port}", tids, self.realtime)
            print(self._rt.line, file=sys.stderr, flush=True)
        self.driver.exhaust_all(tries=self.arm_tries)
        self._arm_with_retry()
        self._armed = True
        self._last_tx = None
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
        self.clock.clear_counts()
        self.stale_samples = self.missing_telemetry = 0
        s = self.driver.latest()
        self._board_t0 = s.board_time_s if s else 0.0
        self._meas = self._measure(s, fresh=True)
        if self.log is not None:
            self.log.append(self._meas)
        return self._meas

    def write(self, command: Command) -> None:
        """Send ``command`` now; it is repeated every period until the next ``write``. A
        command ends the on-board controller, if it runs (the host takes the valves back)."""
        self._onboard_msg = None
        self._command = command
        self._send()
        self._wrote = True

    def advance(self) -> None:
        """Sleep until the next deadline, then take the newest telemetry (fresh or held)."""
        if not self._wrote:
            self._send()
        self._wrote = False
        if self._onboard_msg is not None and self._board_run is not None:
            self._board_run.wait_step()  # the board's controller runs: its frames pace the host
        else:
            self.clock.wait()
        self._take_sample()
        if self.log is not None:
            self.log.append(self._meas)  # type: ignore[arg-type]

    # ---- the controller on the board (protocol v2): the OnBoardPlant capability -------------
    def controller_on_board(
        self, controller: Any, chamber: int, *, opposite: bool = True, feed: bool = True
    ) -> OnBoardRun:
        """``controller`` uploaded to this board (``twin.plant.OnBoardPlant``); a one-line
        ``RigError`` when the board cannot run it (protocol v1, no such port, too large)."""
        self._board_run = OnBoardRun(self, controller, chamber, opposite, feed)
        return self._board_run

    def start_on_board(self, start: CtrlStart, track: tuple[float, float] | None = None) -> None:
        """CTRL_START (ACKed) after the image was uploaded; from now on CTRL_REF each period
        (``track``: the tracking SMC's (u_ff [Pa], target [rad]), the 12-byte CTRL_REF)."""
        self.driver.request(start)
        self._onboard_msg = CtrlRef(float(start.theta_ref_rad), *(track or (None, None)))
        self._last_tx = time.perf_counter()

    def send_on_board_reference(
        self, theta_ref_rad: float, track: tuple[float, float] | None = None
    ) -> None:
        """CTRL_REF now (the period's transmission, as ``write`` is when the host commands);
        ``track``: the tracking SMC's next (u_ff [Pa], target [rad])."""
        old = self._onboard_msg
        if old is None:
            raise PlantError(f"rig at {self.port}: CTRL_REF before start_on_board()")
        tr = (float(track[0]), float(track[1])) if track else (old.u_ff_pa, old.target_rad)
        self._onboard_msg = CtrlRef(float(theta_ref_rad), *tr)
        self._send()
        self._wrote = True

    def send_on_board_refs(self, refs: list[CtrlRef]) -> None:
        """Indexed CTRL_REFs now, in order; ``advance`` repeats the last if nothing is sent."""
        if self._onboard_msg is None:
            raise PlantError(f"rig at {self.port}: CTRL_REF before start_on_board()")
        for ref in refs[:-1]:
            self.driver.send(ref)
        self._onboard_msg = refs[-1]
        self._send()
        self._wrote = True

    def stop_on_board(self) -> None:
        """The host takes the valves back: the next period sends ``write``'s command, exhaust
        all unless one is written (the board's controller ends with that command)."""
        if self._onboard_msg is not None:
            self._onboard_msg = None
            self._command = Command.exhaust_all()

    def read(self) -> Measurement:
        if self._meas is None:
            raise PlantError(f"rig at {self.port}: read() before reset()")
        return self._meas

    def close(self) -> None:
        """End the run: EXHAUST_ALL and DISARM, each confirmed (resent up to ``end_tries``),
        close the port, finish the log; safe to call twice. Ctrl-C / SIGTERM arriving meanwhile
        wait until this is done. Raises :class:`RigError` if the end was not confirmed and no
        other exception is propagating (that one is then kept, the failure is in the log)."""
        if self._closed:
            return
        self._closed = True
        exc = sys.exc_info()[1]  # set when close() runs in a finally during an exception
        failure: RigError | None = None
        masked = threading.current_thread() is threading.main_thread()
        if masked:
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            try:
                self.end_sequence = self.driver.end_run(self.end_tries)
            except RigError as e:
                failure = e
                self.end_sequence = {"error": str(e)}
            self._armed = False
            self.driver.close()
            if self._rt is not None:
                self._rt.release()
            if self.log is not None:
                summary = self.summary()
                if exc is not None:
                    self.log.abort(abort_reason(exc), summary=summary)
                elif failure is not None:
                    self.log.abort(abort_reason(failure), summary=summary)
                else:
                    self.log.complete(summary=summary)
        finally:
            if masked:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
        if failure is not None and exc is None:
            raise failure

    # ---- extras -------------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """Loop and link statistics since ``reset`` (lateness in seconds)."""
        clk = self.clock
        lat = np.array(clk.lateness) if clk.lateness else np.zeros(1)
        return {
            "periods": len(clk.lateness),
            "overruns": clk.overruns,
            "skipped_slots": clk.skipped_slots,
            "lost_frames": self.driver.lost_frames,
            "bad_frames": self.driver.bad_frames,
            "stale_samples": self.stale_samples,
            "missing_telemetry": self.missing_telemetry,
            "lateness_median_s": float(np.median(lat)),
            "lateness_p99_s": float(np.percentile(lat, 99)),
            "lateness_max_s": float(lat.max()),
            "max_command_gap_s": self._worst_gap[0],
            "max_command_gap_end_s": self._worst_gap[1],
            "command_gap_p99_s": float(np.percentile(self._gaps, 99)) if self._gaps else 0.0,
            "error_window_s": self.error_window_s,
            "log_queue_high_water": None if self.log is None else self.log.queue_high_water,
            "realtime": self._rt.as_dict() if self._rt else None,
            "end_sequence": self.end_sequence,
            "on_board": self._board_run.counts() if self._board_run else None,
        }

    # ---- internals ----------------------------------------------------------------------------
    def _arm_with_retry(self, timeout_s: float = 1.0) -> None:
        deadline = time.perf_counter() + timeout_s
        while True:
            try:
                self.driver.arm(tries=self.arm_tries)
                return
            except RigError as exc:
                if "SENSOR_LINK_DOWN" not in str(exc) or time.perf_counter() > deadline:
                    raise
                time.sleep(0.05)

    def _align(self) -> None:
        s = self.driver.wait_telemetry(self.driver.telemetry_count, 4 * self.control_period_s)
        self.clock.anchor(s.received_s if s else time.perf_counter())

    def _run_for(self, seconds: float) -> None:
        for _ in range(max(0, round(seconds / self.control_period_s))):
            self._send()
            self.clock.wait()
            self._take_sample()

    def _send(self) -> None:
        c = self._command
        now = time.perf_counter()
        if self._armed and self._last_tx is not None:
            gap = now - self._last_tx
            self._gaps.append(gap)
            if gap > self._worst_gap[0]:
                self._worst_gap = (gap, now)
        self._last_tx = now
        try:
            if self._onboard_msg is not None:
                self.driver.send(self._onboard_msg)
            elif c.mode is CommandMode.PRESSURE and self.info.pressure_fitted == 0:
                self.driver.set_valves(self._valves_without_sensors(c))
            elif c.mode is CommandMode.PRESSURE:
                self.driver.set_pressures([float(v) for v in c.values])
            else:
                self.driver.set_valves([int(v) for v in c.values])
        except RigError:
            self._raise_if_board_fault()
            raise

    def _valves_without_sensors(self, c: Command) -> list[int]:
        """A rig without pressure sensors cannot regulate: setpoint 0 is exhaust, as the board's
        regulator would do; a non-zero setpoint cannot be honoured (one-line error)."""
        for i, v in enumerate(c.values):
            if float(v) > 0.0:
                raise PlantError(
                    f"rig at {self.port}: pressure setpoint {float(v):g} Pa for chamber {i}, but"
                    " the rig has no pressure sensors; allowed: 0 (valve commands otherwise)"
                )
        return [int(ValveState.EXHAUST)] * len(c.values)

    def _raise_if_board_fault(self) -> None:
        """A command refused because a fault latched: say which fault, not only the refusal."""
        s = self.driver.latest()
        if s is not None and (s.state == RigState.FAULT or s.faults & LATCHED):
            raise PlantError(
                f"rig at {self.port}: {describe_faults(s.faults)} (fault flags"
                f" 0x{s.faults:02X}); the board exhausted all valves"
            ) from None

    def _take_sample(self) -> None:
        try:
            self.driver.check_link()
        except RigError:
            self._raise_if_board_fault()
            raise
        s = self.driver.latest()
        self._check_error_rate()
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
        tick = time.perf_counter()
        if new_frame:
            self.clock.lock_to(s.received_s)
            self._frame_tick = tick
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
        self._meas = self._measure(s, fresh, 0.0 if new_frame else tick - self._frame_tick)

    def _check_error_rate(self) -> None:
        """Lost / corrupt frames within the last ``error_window_s``, against their limits."""
        drv, now = self.driver, time.perf_counter()
        win = self._errors
        win.append((now, drv.lost_frames, drv.bad_frames))
        while len(win) > 2 and win[1][0] <= now - self.error_window_s:
            win.popleft()
        _, lost0, bad0 = win[0]
        lost, bad = drv.lost_frames - lost0, drv.bad_frames - bad0
        w = self.error_window_s
        if lost > self.max_lost_frames:
            raise PlantError(f"rig at {self.port}: {lost} telemetry frames lost within {w:g} s;"
                             f" allowed: {self.max_lost_frames} (max_lost_frames)")  # fmt: skip
        if bad > self.max_bad_frames:
            raise PlantError(f"rig at {self.port}: {bad} corrupt frames received within {w:g} s;"
                             f" allowed: {self.max_bad_frames} (max_bad_frames)")  # fmt: skip

    def _measure(self, s: RigSample | None, fresh: bool, held_s: float = 0.0) -> Measurement:
        """``held_s`` > 0: no new telemetry this period; the row repeats the last frame's values
        but not its time: board time and sample age advance by the host time since then."""
        if s is None:
            return Measurement(0.0, 0.0, 0.0, np.full(6, np.nan), np.full(6, 3, np.int8), False)
        age = 0.0 if math.isnan(s.sample_age_s) else s.sample_age_s
        return Measurement(
            t_s=s.board_time_s + held_s - self._board_t0,
            angle_rad=s.angle_rad,
            direction_rad=s.direction_rad,
            pressure_pa=s.pressure_pa.copy(),
            valve_state=np.array(s.valves, dtype=np.int8),
            fresh=fresh,
            sample_age_s=age + held_s,
            faults=s.faults,
            extras={
                "board_time_s": s.board_time_s,
                "held_s": held_s,
                "seq": s.seq,
                "state": s.state,
                "rx_bad_frames": s.rx_bad_frames,
                "sensor_bad_lines": s.sensor_bad_lines,
                # v3 boards: when the board applied these valve states (log clock) [s]
                "valves_since_s": s.valves_since_s - self._board_t0,
                "valve_changes": s.valve_changes,
            },
        )


__all__ = ["RigPlant", "ValveState"]
