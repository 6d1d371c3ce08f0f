"""Crash-safe rig runs: a CSV log written as it goes, and a session that always ends safe.

``StreamingCsvLog`` writes the columns of ``twin.experiments.runlog.RunRecord.write_csv`` one
row per sample from a writer thread (fsync off the control loop); ``status.json`` says running /
completed / aborted (with the reason). ``rig_session`` guarantees on Ctrl-C, SIGTERM or any
exception: EXHAUST_ALL and DISARM confirmed, port closed, log flushed, run marked aborted.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import math
import os
import queue
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Protocol

from twin.experiments.runlog import PA2KPA, PRESSURE_COLUMNS, SCALAR_COLUMNS, VALVE_COLUMNS, _fmt
from twin.plant import Measurement


def _utc() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")


class SessionAborted(RuntimeError):
    """The run was stopped from outside (SIGTERM)."""


class StreamingCsvLog:
    """Append-as-you-go CSV in ``run_dir`` with the columns of ``RunRecord.write_csv``.

    ``append`` only queues the sample: a writer thread formats, writes, flushes and fsyncs, so
    a slow disk never stalls the control loop. The queue is bounded (``queue_size``); when it is
    full ``append`` waits rather than drop a row. ``complete``/``abort`` drain the queue, fsync
    and write the status file.
    """

    def __init__(
        self,
        run_dir: str | Path,
        *,
        dt_s: float,
        chamber: int,
        release_index: int = 0,
        extra_columns: Sequence[str] = (),
        csv_name: str = "timeseries.csv",
        status_name: str = "status.json",
        fsync_every: int = 5,
        queue_size: int = 4096,
        meta: dict[str, Any] | None = None,
    ) -> None:
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.path = self.dir / csv_name
        self.status_path = self.dir / status_name
        self.chamber = chamber
        self.release_index = release_index
        self.extra = sorted(extra_columns)
        self.fsync_every = max(1, fsync_every)
        self.rows = 0
        self.queue_high_water = 0
        self.meta = dict(meta or {})
        self._status: dict[str, Any] = {}
        self._fh = self.path.open("w", newline="")
        self._fh.write(f"# softtwin run; control period {dt_s} s; chamber {chamber};")
        self._fh.write(f" release sample {release_index}\n")
        self._w = csv.writer(self._fh, lineterminator="\n")
        self._w.writerow(
            [c[0] for c in SCALAR_COLUMNS] + PRESSURE_COLUMNS + VALVE_COLUMNS + self.extra
        )
        self._sync()
        self._write_status("running", None, started_utc=_utc())
        self._q: queue.Queue[tuple | None] = queue.Queue(maxsize=max(1, queue_size))
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._writer, name="rig-log-writer", daemon=True)
        self._thread.start()

    def append(
        self,
        m: Measurement,
        *,
        reference_rad: float = math.nan,
        command_pa: float = 0.0,
        signals: dict[str, float] | None = None,
    ) -> None:
        """Queue one sample (SI in, file units out); written and flushed by the writer thread."""
        if self._error is not None:
            raise OSError(f"run log {self.path}: writing failed ({self._error})")
        if self._thread is None:
            raise ValueError(f"run log {self.path}: append after the run ended")
        self._q.put((m, reference_rad, command_pa, dict(signals) if signals else None))
        self.rows += 1
        self.queue_high_water = max(self.queue_high_water, self._q.qsize())

    def _row(self, m: Measurement, reference_rad: float, command_pa: float,
             signals: dict[str, float] | None) -> list[Any]:  # fmt: skip
        si = {
            "t_s": m.t_s,
            "angle_rad": m.angle_rad,
            "direction_rad": m.direction_rad,
            "signed_angle_rad": m.signed_angle_rad(self.chamber),
            "reference_rad": reference_rad,
            "command_pa": command_pa,
            "fresh": float(m.fresh),
            "sample_age_s": m.sample_age_s,
        }
        row: list[Any] = [_fmt(float(si[attr]) * scale) for _, attr, scale in SCALAR_COLUMNS]
        row += [_fmt(float(p) * PA2KPA) for p in m.pressure_pa]
        row += [int(v) for v in m.valve_state]
        sig = signals or {}
        row += [_fmt(float(sig.get(e, math.nan))) for e in self.extra]
        return row

    def _writer(self) -> None:
        written = 0
        while True:
            item = self._q.get()
            if item is None:
                return
            if self._error is not None:
                continue  # keep draining so append() never blocks on a dead writer
            try:
                self._w.writerow(self._row(*item))
                written += 1
                if self._q.empty() or written % self.fsync_every == 0:
                    self._fh.flush()
                if written % self.fsync_every == 0:
                    os.fsync(self._fh.fileno())
            except (OSError, ValueError) as exc:
                self._error = exc

    def _stop_writer(self) -> None:
        if self._thread is not None:
            self._q.put(None)
            self._thread.join()
            self._thread = None

    def complete(self, **info: Any) -> None:
        self._finish("completed", None, info)

    def abort(self, reason: str, **info: Any) -> None:
        """Mark the run aborted with ``reason`` (one line) and close the file."""
        self._finish("aborted", reason, info)

    def close(self) -> None:
        self._stop_writer()
        if not self._fh.closed:
            self._sync()
            self._fh.close()

    def _finish(self, status: str, reason: str | None, info: dict[str, Any]) -> None:
        if self._status.get("status") in ("completed", "aborted"):
            return
        self.close()
        if self._error is not None and status == "completed":
            status, reason = "aborted", f"log writing failed: {self._error}"
        info.setdefault("release_index", self.release_index)
        info.setdefault("log_queue_high_water", self.queue_high_water)
        self._write_status(status, reason, ended_utc=_utc(), **info)

    def _sync(self) -> None:
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def _write_status(self, status: str, reason: str | None, **extra: Any) -> None:
        self._status.update(status=status, reason=reason, rows=self.rows, csv=self.path.name)
        self._status.update(extra)
        self._status.setdefault("meta", self.meta)
        tmp = self.status_path.with_suffix(".tmp")
        with tmp.open("w") as fh:
            json.dump(self._status, fh, indent=2, default=str)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.status_path)

    @property
    def status(self) -> dict[str, Any]:
        return dict(self._status)


def _reason(exc: BaseException) -> str:
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted (SIGINT / Ctrl-C)"
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def abort_reason(exc: BaseException) -> str:
    """One line for ``status.json`` saying why a run stopped."""
    return _reason(exc)


class SessionPlant(Protocol):
    """What a rig session needs of its plant (``RigPlant`` offers it)."""

    log: StreamingCsvLog | None  # the run's streamed log

    def close(self) -> None: ...

    def summary(self) -> dict[str, Any]: ...


@contextmanager
def rig_session(plant: SessionPlant) -> Iterator[StreamingCsvLog]:
    """Run a host loop inside; whatever happens the log is finished and the plant closed.

    The log is ``plant.log`` (a ``RigPlant`` opened with a log). SIGTERM is turned into
    :class:`SessionAborted` while inside (main thread only).
    """
    log = plant.log
    if log is None:
        raise ValueError("rig_session: the plant has no log; allowed: a plant that streams one")
    old = None
    if threading.current_thread() is threading.main_thread():

        def on_term(signum: int, frame: object) -> None:
            raise SessionAborted("terminated (SIGTERM)")

        old = signal.signal(signal.SIGTERM, on_term)
    try:
        yield log
    except BaseException as exc:
        try:
            _safe_close(plant)  # the end sequence first: its outcome goes into the summary
        finally:  # even if a signal deferred during the end sequence lands now
            log.abort(_reason(exc), summary=_try(plant.summary))
        raise
    else:
        try:
            plant.close()
        except BaseException as exc:  # the end not confirmed, or a signal: say so, and fail
            log.abort(_reason(exc), summary=_try(plant.summary))
            raise
        log.complete(summary=_try(plant.summary))
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


def _try(fn: Callable[[], Any]) -> Any:
    try:
        return fn()
    except Exception:
        return None


def _safe_close(plant: SessionPlant) -> None:
    try:
        plant.close()
    except Exception:  # the log must still be finished
        pass
