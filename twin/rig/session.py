"""Crash-safe rig runs: a CSV log written as it goes, and a session that always ends safe.

``StreamingCsvLog`` writes the columns of ``runlog.RunRecord.write_csv`` one row per sample,
flushing every row and fsyncing every few; ``status.json`` says running / completed / aborted
(with the reason). ``rig_session`` guarantees on Ctrl-C, SIGTERM or any exception: exhaust all
sent, port closed, log flushed, run marked aborted.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import math
import os
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twin.experiments.runlog import PA2KPA, PRESSURE_COLUMNS, SCALAR_COLUMNS, VALVE_COLUMNS, _fmt
from twin.plant import Command, InitialState, Measurement, Plant


def _utc() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")


class SessionAborted(RuntimeError):
    """The run was stopped from outside (SIGTERM)."""


class StreamingCsvLog:
    """Append-as-you-go CSV in ``run_dir`` with the columns of ``RunRecord.write_csv``."""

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
        meta: dict[str, Any] | None = None,
    ) -> None:
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.path = self.dir / csv_name
        self.status_path = self.dir / status_name
        self.chamber = chamber
        self.extra = sorted(extra_columns)
        self.fsync_every = max(1, fsync_every)
        self.rows = 0
        self.meta = dict(meta or {})
        self._status: dict[str, Any] = {}
        self._fh = self.path.open("w", newline="")
        self._fh.write(f"# softtwin run; control period {dt_s} s; chamber {chamber};")
        self._fh.write(f" release sample {release_index}\n")
        self._w = csv.writer(self._fh)
        self._w.writerow(
            [c[0] for c in SCALAR_COLUMNS] + PRESSURE_COLUMNS + VALVE_COLUMNS + self.extra
        )
        self._sync()
        self._write_status("running", None, started_utc=_utc())

    def append(
        self,
        m: Measurement,
        *,
        reference_rad: float = math.nan,
        command_pa: float = 0.0,
        signals: dict[str, float] | None = None,
    ) -> None:
        """One sample (SI in, file units out); flushed now, fsynced every ``fsync_every``."""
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
        self._w.writerow(row)
        self.rows += 1
        self._fh.flush()
        if self.rows % self.fsync_every == 0:
            os.fsync(self._fh.fileno())

    def complete(self, **info: Any) -> None:
        self._finish("completed", None, info)

    def abort(self, reason: str, **info: Any) -> None:
        """Mark the run aborted with ``reason`` (one line) and close the file."""
        self._finish("aborted", reason, info)

    def close(self) -> None:
        if not self._fh.closed:
            self._sync()
            self._fh.close()

    def _finish(self, status: str, reason: str | None, info: dict[str, Any]) -> None:
        if self._status.get("status") in ("completed", "aborted"):
            return
        self.close()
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


@contextmanager
def rig_session(plant: Plant, log: StreamingCsvLog | None = None) -> Iterator[StreamingCsvLog]:
    """Run a host loop inside; whatever happens the log is finished and the plant closed.

    ``log`` defaults to ``plant.log`` (a ``RigPlant`` opened with a log). SIGTERM is turned into
    :class:`SessionAborted` while inside (main thread only).
    """
    log = log if log is not None else getattr(plant, "log", None)
    if log is None:
        raise ValueError("rig_session: log = None and the plant has no log; allowed: a log")
    old = None
    if threading.current_thread() is threading.main_thread():

        def on_term(signum: int, frame: object) -> None:
            raise SessionAborted("terminated (SIGTERM)")

        old = signal.signal(signal.SIGTERM, on_term)
    try:
        yield log
    except BaseException as exc:
        summary = getattr(plant, "summary", None)
        log.abort(_reason(exc), summary=_try(summary))
        _safe_close(plant)
        raise
    else:
        summary = getattr(plant, "summary", None)
        log.complete(summary=_try(summary))
        _safe_close(plant)
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


def _try(fn: Callable[[], Any] | None) -> Any:
    try:
        return fn() if fn else None
    except Exception:
        return None


def _safe_close(plant: Plant) -> None:
    try:
        plant.close()
    except Exception:  # the log must still be finished
        pass


@dataclass
class StepOutput:
    """What a controller returns for one period (reference and command for the log, SI)."""

    command: Command
    reference_rad: float = math.nan
    command_pa: float = 0.0
    signals: dict[str, float] = field(default_factory=dict)


def run_rig_session(
    plant: Plant,
    run_dir: str | Path,
    controller: Callable[[int, Measurement], Command | StepOutput],
    n_steps: int,
    *,
    initial: InitialState | None = None,
    chamber: int = 0,
    extra_columns: Sequence[str] = (),
    meta: dict[str, Any] | None = None,
) -> StreamingCsvLog:
    """Reset, then ``n_steps`` of: log measurement, controller, write, advance, read.

    The log is written as it goes; on any error or interrupt the run is marked aborted, exhaust
    all is sent and the port closed, then the exception propagates.
    """
    log = StreamingCsvLog(
        run_dir, dt_s=plant.control_period_s, chamber=chamber, extra_columns=extra_columns,
        meta=meta,
    )  # fmt: skip
    if getattr(plant, "log", None) is not None:
        raise ValueError("run_rig_session: the plant already streams its own log; allowed: one")
    with rig_session(plant, log):
        m = plant.reset(initial or InitialState())
        for k in range(n_steps):
            out = controller(k, m)
            step = out if isinstance(out, StepOutput) else StepOutput(out)
            log.append(m, reference_rad=step.reference_rad, command_pa=step.command_pa,
                       signals=step.signals)  # fmt: skip
            plant.write(step.command)
            plant.advance()
            m = plant.read()
    return log
