"""The virtual rig: a pseudo-terminal that answers protocol v2 (or v1) as the firmware does.

Behind the port: ``twin.rig.board.core.RigCore`` (the firmware's state machine, mirrored) and any
``twin.plant.Plant`` as the robot, stepped one control period per 20 ms of wall time. The
orientation sensor's samples reach the core as the Bluetooth sensor lines the board parses, with
optional latency, jitter and drops. Fault injection on the host link: garbage, dropped and split
frames, disconnect after N seconds. With protocol v2 the on-board controller runs as on the board:
the firmware's own controller.c, built for this host (``twin.rig.board.c_controller.CController``).

    twin emulate --plant twin            # prints the device path, then serves
"""

from __future__ import annotations

import heapq
import importlib
import json
import math
import os
import queue
import random
import select
import sys
import threading
import time
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import IO, Any

from twin.plant import Command, InitialState, Plant
from twin.rig import RigError
from twin.rig.board.core import MODE_VALVES, U32, RigCore, RigState, format_sensor_line
from twin.rig.board.onboard import OnBoard
from twin.rig.board.regulator import RegulatorConfig
from twin.rig.protocol import codec
from twin.rig.protocol.framing import Deframer
from twin.rig.realtime import EMULATOR_FIFO_PRIORITY, enter_realtime

POLL_S = 0.002  # the core's poll granularity (the Mega's loop() runs far faster)
MAX_CATCH_UP_S = 0.2  # physics stepped at once after a stall of the emulator; longer is skipped


@dataclass
class EmulatorConfig:
    """Board configuration and fault injection; probabilities per sample or frame."""

    caps: codec.Caps = field(default_factory=codec.caps_v3)  # a v3 board, controller on board
    sensor_latency_s: float = 0.0  # Bluetooth transit [s]
    sensor_jitter_s: float = 0.0  # extra uniform 0..jitter [s]
    sensor_drop: float = 0.0  # probability a sample never arrives
    sensor_stop_after_s: float | None = None  # sensor goes silent (link loss) [s]
    garbage: float = 0.0  # probability of 1..8 garbage bytes before an outgoing frame
    drop_frames: float = 0.0  # probability an outgoing frame is not sent
    split_frames: float = 0.0  # probability an outgoing frame is written in two parts
    disconnect_after_s: float | None = None  # close the port and exit [s]
    boot_delay_s: float = 0.0  # bootloader time after reset: host bytes ignored, junk sent [s]
    duration_s: float | None = None  # exit after this long [s]
    seed: int = 0
    event_log: str | None = None  # JSON lines: host commands received, trips
    regulator: str = "firmware"  # firmware: the board's regulator; twin: the twin's own
    valve_model: RegulatorConfig = field(default_factory=RegulatorConfig)  # the board's config
    realtime: bool = True  # SCHED_FIFO / nice, locked memory, frozen GC if the OS permits


def open_pty() -> tuple[int, int, str]:
    """(master fd, slave fd, slave path); raw mode is set before anything is written."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


class SensorLink:
    """The orientation sensor's Bluetooth link as the board sees it: samples dropped with
    ``cfg.sensor_drop``, none after ``cfg.sensor_stop_after_s``, each arriving
    ``cfg.sensor_latency_s`` plus up to ``cfg.sensor_jitter_s`` later, in order (SPP is a
    stream). Times [s] on the caller's clock; ``rng`` is the emulator's, shared."""

    def __init__(self, cfg: EmulatorConfig, rng: random.Random) -> None:
        self.cfg = cfg
        self.rng = rng
        self._queue: list[tuple[float, int, bytes]] = []  # heap (arrival, n, line)
        self._n = 0
        self._last_arrival = 0.0

    def send(self, t: float, elapsed_s: float, angle_rad: float, direction_rad: float) -> None:
        """A sample taken at ``t``, ``elapsed_s`` after boot (for the stop)."""
        c = self.cfg
        if c.sensor_stop_after_s is not None and elapsed_s >= c.sensor_stop_after_s:
            return
        if c.sensor_drop and self.rng.random() < c.sensor_drop:
            return
        arrival = t + c.sensor_latency_s + self.rng.uniform(0.0, c.sensor_jitter_s)
        arrival = max(arrival, self._last_arrival)
        self._last_arrival = arrival
        self._n += 1
        line = format_sensor_line(math.degrees(angle_rad), math.degrees(direction_rad))
        heapq.heappush(self._queue, (arrival, self._n, line))

    def next_arrival(self) -> float | None:
        return self._queue[0][0] if self._queue else None

    def arrived(self, until: float) -> list[bytes]:
        """The lines that have arrived by ``until``, oldest first (removed from the link)."""
        out = []
        while self._queue and self._queue[0][0] <= until:
            out.append(heapq.heappop(self._queue)[2])
        return out


class VirtualRig:
    """Runs the board loop on ``master`` until disconnect/duration; returns an exit code."""

    def __init__(self, plant: Plant, cfg: EmulatorConfig, master: int) -> None:
        self.plant = plant
        self.cfg = cfg
        self.master = master
        self.rng = random.Random(cfg.seed)
        self.boot = time.perf_counter()
        self.core = RigCore(cfg.caps, self._now_us(), self._emit, cfg.valve_model, v2=OnBoard)
        self._out: deque[tuple[float, bytes]] = deque()  # (not before [perf s], bytes)
        self._link = SensorLink(cfg, self.rng)
        self._watch = Deframer()
        self._events: IO[str] | None = open(cfg.event_log, "a") if cfg.event_log else None
        self._event_q: queue.Queue[str | None] = queue.Queue(maxsize=8192)
        self._event_thread: threading.Thread | None = None
        if self._events is not None:
            self._event_thread = threading.Thread(target=self._write_events, daemon=True)
            self._event_thread.start()
        self.max_loop_gap_s = 0.0
        self._m = None  # the plant's latest measurement
        self._last_state = (self.core.state, self.core.faults)
        self.stats = {"steps": 0, "caught_up": 0, "overruns": 0, "tx_dropped": 0, "tx_blocked": 0}

    def _now_us(self) -> int:
        return int((time.perf_counter() - self.boot) * 1e6) & U32

    def _event(self, **kv: object) -> None:
        """Queue one JSON line (``t``: seconds since boot, ``us``: the core's clock)."""
        if self._events:
            kv["t"] = round(time.perf_counter() - self.boot, 6)
            kv.setdefault("us", self._now_us())
            self._event_q.put(json.dumps(kv))

    def _write_events(self) -> None:
        assert self._events is not None
        while (line := self._event_q.get()) is not None:
            self._events.write(line + "\n")
            if self._event_q.empty():
                self._events.flush()

    def close(self) -> None:
        """Finish the event log (the writer thread drains its queue first)."""
        if self._event_thread is not None:
            self._event_q.put(None)
            self._event_thread.join(5)
            self._event_thread = None
        if self._events is not None:
            self._events.close()
            self._events = None

    def _emit(self, data: bytes) -> None:
        c = self.cfg
        if c.drop_frames and self.rng.random() < c.drop_frames:
            self.stats["tx_dropped"] += 1
            return
        now = time.perf_counter()
        if c.garbage and self.rng.random() < c.garbage:
            junk = bytes(self.rng.getrandbits(8) for _ in range(self.rng.randint(1, 8)))
            self._out.append((now, junk))
        if c.split_frames and self.rng.random() < c.split_frames and len(data) > 2:
            cut = self.rng.randrange(1, len(data))
            self._out.append((now, data[:cut]))
            self._out.append((now + 0.001, data[cut:]))
        else:
            self._out.append((now, data))

    def _flush_out(self, now: float) -> None:
        while self._out and self._out[0][0] <= now:
            at, data = self._out.popleft()
            try:
                n = os.write(self.master, data)
                if n < len(data):  # a partial write: the rest goes out next, not lost
                    self._out.appendleft((at, data[n:]))
                    return
            except BlockingIOError:
                self.stats["tx_blocked"] += 1  # nobody reading: a USB CDC port drops too
            except OSError:
                self.stats["tx_blocked"] += 1

    def _on_host(self, data: bytes) -> None:
        now_us = self._now_us()
        self.core.on_host_bytes(data, now_us)
        if self._events:
            for p in self._watch.feed(data):
                try:
                    mtype, seq, _ = codec.check(p)
                    name = codec.MsgType(mtype).name
                except (codec.CodecError, ValueError):
                    continue
                self._event(rx=name, seq=seq, us=now_us, payload=p.hex())

    def _read_host(self) -> None:
        """Take every byte the host has sent so far (the port is non-blocking)."""
        while True:
            try:
                data = os.read(self.master, 4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # EIO: no host has the port open; do not spin on it
                time.sleep(POLL_S)
                return
            if not data:
                return
            self._on_host(data)

    def _step_physics(self, now: float) -> None:
        core = self.core
        delegate = self.cfg.regulator == "twin" and self.plant.regulates_pressure
        if delegate and core.state == RigState.ARMED and core.mode != MODE_VALVES:
            # --regulator twin: the twin's own valve-level regulator (1 ms, predicting) stands in
            # for the board's predictive regulator and reports the valve states. The default
            # (firmware) keeps the core's regulator, run on every poll as the board does.
            fitted = self.cfg.caps.pressure_fitted
            sp = [
                core.setpoints[i] * 10.0 if fitted >> i & 1 else 0.0
                for i in range(len(core.valves))
            ]
            self.plant.write(Command.pressures(sp))
        else:
            self.plant.write(Command.valves(list(core.valves)))
        self.plant.advance()
        m = self.plant.read()
        if delegate and core.state == RigState.ARMED and core.mode != MODE_VALVES:
            core.valves = [int(v) for v in m.valve_state]
        fitted = self.cfg.caps.pressure_fitted
        for i, p in enumerate(m.pressure_pa):
            if fitted >> i & 1:
                self.core.set_pressure_dapa(i, 0 if math.isnan(p) else round(p / 10.0))
        self._m = m

    def _sensor_sample(self, now: float) -> None:
        """One orientation sample of the latest physics state onto the Bluetooth link."""
        m = self._m
        if m is not None:
            self._link.send(now, now - self.boot, m.angle_rad, m.direction_rad)

    def _boot(self) -> None:
        """Bootloader: discards what the host sends, prints a little junk, then the sketch runs."""
        end = time.perf_counter() + self.cfg.boot_delay_s
        try:
            os.write(self.master, b"\x1b\x14\x10junk")
        except OSError:
            pass
        while (left := end - time.perf_counter()) > 0:
            r, _, _ = select.select([self.master], [], [], min(left, 0.05))
            if r:
                try:
                    os.read(self.master, 4096)
                except OSError:
                    time.sleep(0.01)
        self.boot = time.perf_counter()
        self.core = RigCore(
            self.cfg.caps, self._now_us(), self._emit, self.cfg.valve_model, v2=OnBoard
        )
        self._last_state = (self.core.state, self.core.faults)

    def run(self) -> int:
        ts = self.cfg.caps.telemetry_period_us * 1e-6
        # physics at the plant's own period (--regulator firmware with the twin: 5 ms, so the
        # board's regulator sees pressures as they change); orientation samples every ts
        dt_phys = float(self.plant.control_period_s)  # declared by every Plant
        if self.cfg.boot_delay_s > 0:
            self._boot()
        self.plant.reset(InitialState(settle_s=0.0))
        self._m = None
        next_step = next_sample = self.boot
        end = None if self.cfg.duration_s is None else self.boot + self.cfg.duration_s
        cut = self.cfg.disconnect_after_s
        cut_at = None if cut is None else self.boot + cut
        last_pass = time.perf_counter()
        while True:
            now = time.perf_counter()
            self.max_loop_gap_s = max(self.max_loop_gap_s, now - last_pass)
            last_pass = now
            if cut_at is not None and now >= cut_at:
                self._event(disconnect=True)
                return 0
            if end is not None and now >= end:
                return 0
            wake = min(next_step, next_sample, now + POLL_S)
            arrival = self._link.next_arrival()
            if arrival is not None:
                wake = min(wake, arrival)
            if self._out:
                wake = min(wake, self._out[0][0])
            r, _, _ = select.select([self.master], [], [], max(0.0, wake - now))
            now = time.perf_counter()
            if now >= next_step:
                # The robot does not wait for the board: the slots a stall of this process
                # missed are stepped now with the valves the board had (a real robot moves on,
                # and the board's clock, hence the log's, went on), BEFORE the host bytes that
                # arrived meanwhile act. Beyond MAX_CATCH_UP_S they are skipped and counted.
                due = int((now - next_step) / dt_phys) + 1
                n = min(due, max(1, round(MAX_CATCH_UP_S / dt_phys)))
                for _ in range(n):
                    self._step_physics(now)
                self.stats["steps"] += n
                self.stats["caught_up"] += n - 1
                self.stats["overruns"] += due - n
                next_step += due * dt_phys
            if r:
                self._read_host()
            if now >= next_sample:
                self._sensor_sample(now)
                next_sample += ts
                if now - next_sample > ts:
                    next_sample += int((now - next_sample) / ts) * ts
            for line in self._link.arrived(now):
                self.core.on_sensor_bytes(line, self._now_us())
            # Whatever the host sent while this process was busy (physics) or descheduled is on
            # the wire already: the board would have read it. Read it before the watchdog judges.
            self._read_host()
            self.core.poll(self._now_us())
            state = (self.core.state, self.core.faults)
            if state != self._last_state:
                self._last_state = state
                self._event(state=int(state[0]), faults=int(state[1]), valves=self.core.valves,
                            loop_gap_max_us=round(self.max_loop_gap_s * 1e6))  # fmt: skip
            self._flush_out(time.perf_counter())


def resolve_plant_factory(
    spec: str, config: str | None = None, regulator: str = "firmware", board_tick: bool = False
) -> Callable[[], Plant]:
    """``twin`` (the MuJoCo twin, ``twin.physics.twin_plant.TwinPlant``) or ``module:callable``.

    ``regulator = "firmware"``: the twin steps (and couples gas and body) every gas step (1 ms)
    so the emulated board's regulator acts at close to its own rate on changing pressures (its
    pulses are then whole 1 ms steps: the board's hold band must contain one, firmware/README.md).
    ``board_tick``: step at the board's regulator tick instead (``pneumatics.board_tick_s``, the
    firmware image's Timer3 rate; the physics step made that short when longer), so that the
    firmware's pulses reach the twin as the board times them (``twin emulate --firmware``). The
    twin's own actuation is always ``ideal`` here: the board behind it is the regulator.
    """
    if regulator not in ("firmware", "twin"):
        raise RigError(f"--regulator = {regulator!r}; allowed: firmware, twin")
    if spec == "twin":
        try:
            sim = importlib.import_module("twin.physics.twin_plant")
            cls = sim.TwinPlant
        except (ImportError, AttributeError) as exc:
            raise RigError(
                f"--plant twin: twin.physics.twin_plant.TwinPlant is not available ({exc});"
                " allowed: twin or MODULE:CALLABLE"
            ) from exc
        from twin.physics.config import TwinConfig, load_config

        def make() -> Plant:
            cfg = load_config(config) if config is not None else TwinConfig()
            cfg = cfg.with_overrides({"pneumatics.actuation": "ideal"})
            if regulator == "firmware":  # the board regulates at kHz: step at the physics step
                step = cfg.sim.physics_dt_s
                if board_tick:
                    step = min(step, cfg.pneumatics.board_tick_s)
                cfg = cfg.with_overrides({"sim.physics_dt_s": step, "sim.control_period_s": step})
            return cls(cfg)

        return make
    mod, sep, attr = spec.partition(":")
    if not sep:
        raise RigError(f"--plant = {spec!r}; allowed: twin or MODULE:CALLABLE")
    try:
        obj = getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError) as exc:
        raise RigError(f"--plant = {spec!r}: cannot import ({exc})") from exc
    return (lambda: obj(config)) if config is not None else obj


def emulate(
    plant_factory: Callable[[], Plant],
    cfg: EmulatorConfig,
    announce: Callable[[str], None] | None = None,
) -> int:
    """Open a pty, announce its path (default: one line on stdout), serve until done."""
    return serve_on_pty(
        plant_factory, lambda plant, master: VirtualRig(plant, cfg, master), announce,
        lambda: enter_realtime(
            "twin emulate", enabled=cfg.realtime, priority=EMULATOR_FIFO_PRIORITY
        ),
    )  # fmt: skip


def serve_on_pty(
    plant_factory: Callable[[], Plant],
    make_rig: Callable[[Plant, int], Any],
    announce: Callable[[str], None] | None,
    realtime: Callable[[], Any],
) -> int:
    """The virtual rigs' common frame: a pty, the plant, the path announced (default: one line
    on stdout), the real-time request reported on stderr, ``rig.run()``; the rig, the plant and
    the pty closed whatever happens. Returns ``rig.run()``'s exit code."""
    master, slave, path = open_pty()
    try:
        plant = plant_factory()
        rig = make_rig(plant, master)
        if announce is None:
            print(path, flush=True)
        else:
            announce(path)
        grant = realtime()
        print(grant.line, file=sys.stderr, flush=True)
        try:
            return rig.run()
        finally:
            grant.release()
            rig.close()
            try:
                plant.close()
            except Exception:  # the port is going away anyway
                pass
    finally:
        os.close(master)
        os.close(slave)
