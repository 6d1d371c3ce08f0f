"""The virtual rig with the real firmware: the built ``.elf`` in simavr, the twin behind its pins.

``twin emulate --firmware [ELF]``: the host talks to the firmware's own bytes on UART0 (a pty);
the board and the plant advance in lockstep, one plant step (the twin's physics step, 1 ms) at a
time, paced to the wall clock. At each step boundary t_k:

- the valve pins (sketch: chamber i on Mega pins A = 22 + 2i, B = 23 + 2i) are read and the
  plant steps [t_k, t_k + dt) with those valve states;
- the chamber pressures at t_k are on the ADC inputs A0..A5 (0.5 V + 40 mV/kPa, the sketch's
  ratiometric sensor; the image decides which it reads);
- every ``SENSOR_PERIOD_S`` an orientation line of the plant's (sensor-link) angle is queued on
  UART1 to arrive after the emulator's latency / jitter / drops, as ``twin.rig.board.emulator``
  does;
- host bytes that came in on the pty enter UART0.

Pacing: the board runs one step, then sleeps until the wall clock reaches that board time. A
step that ends more than ``LATE_S`` behind is a late step; beyond ``SLIP_S`` behind the emulator
stops trying to catch up and re-anchors its clock (a slip). Both are counted, reported on stderr
when they happen and at the end, and in the event log.
"""

from __future__ import annotations

import json
import math
import random
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from twin.plant import Command, InitialState, Plant
from twin.rig import RigError
from twin.rig.board.emulator import EmulatorConfig, SensorLink, serve_on_pty
from twin.rig.board.firmware_sim import SimulatedBoard
from twin.rig.board.regulator import EXHAUST, HOLD, INFLATE
from twin.rig.realtime import enter_realtime

SENSOR_PERIOD_S = 0.02  # one orientation line per 20 ms, as the Python virtual rig sends
LATE_S = 0.005  # a step that ends this far behind the wall clock is late [s]
SLIP_S = 0.1  # this far behind, the clock is re-anchored instead of caught up [s]
SLEEP_MIN_S = 2e-4  # ahead by less than this: run on (a sleep wakes up ~0.1 ms late anyway)
# Mega 2560 digital pins 22..37: PA0..PA7 then PC7..PC0 (variants/mega/pins_arduino.h)
MEGA_PINS = {22 + i: ("A", i) for i in range(8)} | {30 + i: ("C", 7 - i) for i in range(8)}
VALVE_PINS = [(MEGA_PINS[22 + 2 * i], MEGA_PINS[23 + 2 * i]) for i in range(6)]  # (A, B)
PRESSURE_ADC = list(range(6))  # A0..A5


def valve_state(a: int, b: int) -> int:
    """The 3/3 valve's state from its two solenoid pins (the sketch's drive_valve): A = B = 1
    inflates, A = 0 B = 1 holds, B = 0 exhausts (the exhaust path is open whatever A is)."""
    if not b:
        return EXHAUST
    return INFLATE if a else HOLD


def pressure_mv(gauge_pa: float) -> float:
    """The sensor's output [mV]: 0.5 V at 0, 4.5 V at 100 kPa gauge (clipped to 0..5 V)."""
    if math.isnan(gauge_pa):
        return 500.0
    return min(5000.0, max(0.0, 500.0 + 4000.0 * gauge_pa / 100e3))


class FirmwareRig:
    """Runs ``elf`` on ``master`` with ``plant`` behind it until duration / disconnect / signal."""

    def __init__(
        self,
        plant: Plant,
        cfg: EmulatorConfig,
        master: int,
        elf: str | Path,
        pace: bool = True,
        say: Callable[[str], None] | None = None,
    ) -> None:
        self.plant, self.cfg, self.pace = plant, cfg, pace
        self.board = SimulatedBoard(elf, master)
        self.dt = float(plant.control_period_s)
        self.cycles_per_step = round(self.dt * self.board.f_cpu_hz)
        if abs(self.cycles_per_step / self.board.f_cpu_hz - self.dt) > 1e-12:
            raise RigError(f"plant control_period_s = {self.dt}; allowed: a whole number of"
                           " 16 MHz cycles")  # fmt: skip
        self.rng = random.Random(cfg.seed)
        self.say = say or (lambda s: print(s, file=sys.stderr, flush=True))
        self._events: IO[str] | None = open(cfg.event_log, "a") if cfg.event_log else None
        self._link = SensorLink(cfg, self.rng)  # board time [s]
        self._pins = {"A": 0, "C": 0}  # as of the last logged change
        self._logged = [EXHAUST] * 6
        self.k = 0
        self._rx = self._tx = 0  # host bytes in / out so far (event log)
        self.late_steps = 0
        self.slips = 0
        self.slipped_s = 0.0
        self.max_lag_s = 0.0
        self.wall_s = 0.0
        self.cpu_s = 0.0
        self.exit_reason = ""
        self._stop = False

    def stop(self) -> None:
        """End ``run`` after the current step (from another thread)."""
        self._stop = True

    # ---- one step ------------------------------------------------------------------------------
    def _read_valves(self) -> list[int]:
        ports = {p: self.board.pins(p) for p in ("A", "C")}
        return [valve_state(ports[a[0]] >> a[1] & 1, ports[b[0]] >> b[1] & 1)
                for a, b in VALVE_PINS]  # fmt: skip

    def _log_changes(self) -> None:
        """Valve states at the exact board time of each pin change (event log only)."""
        changes = self.board.changes()  # drained every step, or its buffer fills
        if self._events is None:
            return
        f = self.board.f_cpu_hz
        for cycle, port, value in changes:
            if port not in self._pins:
                continue
            self._pins[port] = value
            valves = [valve_state(self._pins[a[0]] >> a[1] & 1, self._pins[b[0]] >> b[1] & 1)
                      for a, b in VALVE_PINS]  # fmt: skip
            if valves != self._logged:
                self._logged = valves
                self._event(valves=valves, us=cycle * 1_000_000 // f)

    def step(self) -> None:
        """Inputs at t_k, the plant over [t_k, t_k + dt) with the valves at t_k, the board to
        t_k + dt."""
        t = self.k * self.dt
        m = self.plant.read()
        for i, ch in enumerate(PRESSURE_ADC):  # all six: the image decides which it reads
            self.board.adc_mv(ch, pressure_mv(float(m.pressure_pa[i])))
        if self.k % max(1, round(SENSOR_PERIOD_S / self.dt)) == 0:
            self._link.send(t, t, m.angle_rad, m.direction_rad)
            self._event(sample=round(math.degrees(m.angle_rad), 4), us=round(t * 1e6))
        for line in self._link.arrived(t + 1e-12):
            self.board.sensor(line)
        valves = self._read_valves()
        self.plant.write(Command.valves(valves))
        self.plant.advance()
        self.k += 1
        rc = self.board.run_to(self.k * self.cycles_per_step)
        if rc:
            raise RigError(f"--firmware: the simulated board stopped (simavr state {rc})")
        self._log_changes()
        if self._events is not None:
            st = self.board.stats()
            rx, tx = st["host_rx_bytes"] - self._rx, st["host_tx_bytes"] - self._tx
            self._rx, self._tx = st["host_rx_bytes"], st["host_tx_bytes"]
            if rx:  # entered the board's receiver from t on
                self._event(host_rx=rx, us=round(t * 1e6))
            if tx:  # sent by the board during [t, t + dt)
                self._event(host_tx=tx, us=round(self.k * self.dt * 1e6))

    # ---- the loop ------------------------------------------------------------------------------
    def _event(self, **kv: object) -> None:
        if self._events is not None:
            self._events.write(json.dumps(kv) + "\n")

    def _late(self, lag: float) -> None:
        self.late_steps += 1
        if self.late_steps == 1:
            at = self.k * self.dt
            self.say(
                f"twin emulate --firmware: late at board time {at:.3f} s ({lag * 1e3:.1f} ms"
                " behind the wall clock; counted, summary at exit)"
            )

    def _say_slip(self, lag: float) -> None:
        self.say(
            f"twin emulate --firmware: {lag * 1e3:.0f} ms behind at board time"
            f" {self.k * self.dt:.3f} s: clock re-anchored (slip {self.slips}; this machine is"
            " slower than real time)"
        )

    def run(self) -> int:
        """Serve until ``duration_s`` / ``disconnect_after_s`` of board time or an interrupt."""
        c = self.cfg
        self.plant.reset(InitialState(settle_s=0.0))
        end_s = min(v for v in (c.duration_s, c.disconnect_after_s, math.inf) if v is not None)
        n_end = math.inf if math.isinf(end_s) else round(end_s / self.dt)
        t0 = time.perf_counter()
        cpu0 = time.process_time()
        anchor = t0
        last_slip_note = -math.inf
        try:
            while self.k < n_end and not self._stop:
                self.step()
                if not self.pace:
                    continue
                now = time.perf_counter()
                lag = now - (anchor + self.k * self.dt)
                if lag < -SLEEP_MIN_S:
                    time.sleep(-lag)
                    continue
                self.max_lag_s = max(self.max_lag_s, lag)
                if lag > LATE_S:
                    self._late(lag)
                if lag > SLIP_S:
                    self.slips += 1
                    self.slipped_s += lag
                    anchor += lag
                    self._event(slip_s=round(lag, 6), us=round(self.k * self.dt * 1e6))
                    if now - last_slip_note > 5.0:
                        last_slip_note = now
                        self._say_slip(lag)
            if self._stop:
                self.exit_reason = "stopped"
            else:
                self.exit_reason = "duration" if c.duration_s == end_s else "disconnect"
        except KeyboardInterrupt:
            self.exit_reason = "signal"
        finally:
            self.wall_s = time.perf_counter() - t0
            self.cpu_s = time.process_time() - cpu0
        return 0

    def summary(self) -> dict[str, Any]:
        board_s = self.k * self.dt
        return {
            "board_s": round(board_s, 6),
            "wall_s": round(self.wall_s, 6),
            "board_per_wall": round(board_s / self.wall_s, 4) if self.wall_s > 0 else None,
            "cpu_share": round(self.cpu_s / self.wall_s, 4) if self.wall_s > 0 else None,
            "late_steps": self.late_steps,
            "late_threshold_s": LATE_S,
            "max_lag_s": round(self.max_lag_s, 6),
            "slips": self.slips,
            "slipped_s": round(self.slipped_s, 6),
            "paced": self.pace,
            "exit": self.exit_reason,
            **self.board.stats(),
        }

    def close(self) -> dict[str, Any]:
        """The summary (also one line on stderr and the last event), then release the board."""
        s = self.summary()
        us = 1e6 / self.board.f_cpu_hz
        self.say(
            f"twin emulate --firmware: board {s['board_s']:.3f} s in {s['wall_s']:.3f} s wall;"
            f" {s['late_steps']} late steps (> {LATE_S * 1e3:g} ms behind), max lag"
            f" {s['max_lag_s'] * 1e3:.1f} ms, {s['slips']} slips ({s['slipped_s'] * 1e3:.0f} ms"
            f" re-anchored); host bytes in {s['host_rx_bytes']} out {s['host_tx_bytes']}"
            f" dropped {s['host_tx_dropped']}; board loop worst"
            f" {s['loop_max_cycles'] * us:.0f} us, regulator tick worst"
            f" {s['tick_max_cycles'] * us:.0f} us (period worst"
            f" {s['tick_gap_max_cycles'] * us:.0f} us), TX frames dropped {s['tx_frames_dropped']}"
        )
        self._event(summary=s)
        if self._events is not None:
            self._events.close()
            self._events = None
        self.board.close()
        return s


def emulate_firmware(
    plant_factory: Callable[[], Plant],
    cfg: EmulatorConfig,
    elf: str | Path,
    announce: Callable[[str], None] | None = None,
) -> int:
    """Open a pty, announce its path (default: one line on stdout), run the firmware on it."""
    # no SCHED_FIFO: simavr computes most of the time; a busy real-time process would starve
    # the host's loop on a small machine (and the kernel throttles it: seen here, 2 % speed)
    return serve_on_pty(
        plant_factory, lambda plant, master: FirmwareRig(plant, cfg, master, elf), announce,
        lambda: enter_realtime("twin emulate --firmware", enabled=cfg.realtime, fifo=False),
    )  # fmt: skip
