"""A softtwin run log (``RunRecord.write_csv`` format) read for calibration.

Columns used: ``time_s``; the angle (``signed_angle_deg``, or ``angle_deg`` with ``direction_deg``
projected on the bending plane of the header's chamber); the applied valve states
``valve0..valve5`` (1 inflate, 2 hold, 3 exhaust) and/or the chamber gauge pressures
``p0_kpa..p5_kpa``. The header comment gives the control period, chamber and release sample.
Everything returned is SI (s, rad, Pa). Any problem raises :class:`CalibrationError` with one
line naming the file, the column and the line.

Sample k is taken at the start of control period k, before that period's command acts (the
convention of every softtwin loop), so the valve state logged at sample k + 1 is the one
commanded for period k.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin.ident.data import IdentificationError
from twin.ident.logs import DEFAULT_JITTER_TOL, read_csv_columns
from twin.plant import CHAMBER_SPACING_RAD, N_CHAMBERS

VALVE_COLUMNS = tuple(f"valve{i}" for i in range(N_CHAMBERS))
PRESSURE_COLUMNS = tuple(f"p{i}_kpa" for i in range(N_CHAMBERS))
ANGLE_COLUMN = "signed_angle_deg"
TIME_COLUMN = "time_s"
# a rig log (protocol v3 board): when the board applied the row's valve states, on the log's
# clock [s], and how many times it changed them (u8, wraps); the board's sample age [s]
SINCE_COLUMN = "valves_since_s"
CHANGES_COLUMN = "valve_changes"
AGE_COLUMN = "sample_age_s"
# the header's control period and the median time step must agree to this fraction
JITTER_TOL = DEFAULT_JITTER_TOL  # one rule with identify: |diff(t) - Ts| <= 1 % of Ts is uniform
MAX_GAP_S = 1.0  # longest time without a fresh sample [s]
MIN_CYCLES = 2  # at least one to fit on and one to validate on
MIN_SAMPLES = 20


class CalibrationError(ValueError):
    """A log, parameter or option calibration cannot use (one-line message)."""


@dataclass
class CalibrationLog:
    """One run, SI. ``valves``/``pressure_pa`` are None when the log lacks those columns."""

    name: str  # file name (or "run record") used in messages
    dt: float  # control period [s]
    chamber: int  # chamber whose bending plane signs the angle
    t: np.ndarray  # (N,) sample times [s]
    angle_rad: np.ndarray  # (N,) signed bending angle [rad]
    valves: np.ndarray | None  # (N, 6) applied valve states
    pressure_pa: np.ndarray | None  # (N, 6) gauge pressures [Pa]
    cycle_starts: np.ndarray  # sample indices where the chamber starts inflating
    first_data_line: int = 2  # file line of sample 0
    valid: np.ndarray | None = None  # (N,) False where the sample is stale (``fresh`` = 0)
    meta: dict[str, Any] = field(default_factory=dict)
    valves_since: np.ndarray | None = None  # (N,) when the board applied row k's valves [s]
    valve_changes: np.ndarray | None = None  # (N,) the board's count of valve changes (mod 256)
    angle_t: np.ndarray | None = None  # (N,) when each angle was measured, up to a constant [s]
    perp_rad: np.ndarray | None = None  # (N,) off-plane bend: perpendicular to the chamber's plane
    # median over fresh rows of the recorded sample age [s] (None: the log has none). The fitted
    # sensor latency includes it; latency - age_median_s is what came before the age began (on a
    # rig: the sensor's own delay and the Bluetooth transit, before the board had the sample)
    age_median_s: float | None = None
    max_jitter_s: float = 0.0  # max |diff(t) - Ts| between fresh rows, per period [s]

    def __post_init__(self) -> None:
        if self.valid is None:
            self.valid = np.ones(self.t.size, dtype=bool)
        if self.angle_t is None:
            self.angle_t = self.t

    @property
    def clock_is_exact(self) -> bool:
        """Sample k at exactly k * dt: a twin's log (a board's clock jitters by microseconds)."""
        return bool(np.allclose(self.t, np.arange(self.t.size) * self.dt, rtol=0, atol=1e-9))

    @property
    def jittered(self) -> bool:
        """Sampling off the uniform grid by more than identification accepts without
        ``--resample`` (``twin.ident.logs.DEFAULT_JITTER_TOL`` of Ts); the replay runs on the
        log's own clock, so calibration takes it as it is."""
        return self.max_jitter_s > JITTER_TOL * self.dt

    @property
    def n_stale(self) -> int:
        """Samples the rig repeated from an older reading (``fresh`` = 0 in the log)."""
        return int(self.t.size - np.count_nonzero(self.valid))

    def __len__(self) -> int:
        return int(self.t.size)

    def driven_chambers(self) -> list[int]:
        """Chambers that are ever inflated (by valve state or pressure above 1 kPa)."""
        out = set()
        if self.valves is not None:
            out |= {i for i in range(N_CHAMBERS) if np.any(self.valves[:, i] == 1)}
        if self.pressure_pa is not None:
            p = np.nan_to_num(self.pressure_pa)
            out |= {i for i in range(N_CHAMBERS) if np.any(p[:, i] > 1e3)}
        return sorted(out)

    def split_index(self, fit_fraction: float = 0.7) -> int:
        """First sample of the validation part: whole cycles when the log has them."""
        n_cyc = self.cycle_starts.size
        if n_cyc >= MIN_CYCLES:
            n_fit = min(max(1, round(fit_fraction * n_cyc)), n_cyc - 1)
            return int(self.cycle_starts[n_fit])
        return max(2, min(len(self) - 2, round(fit_fraction * len(self))))


def _where(name: str, line0: int | None, k: int) -> str:
    return f"{name} line {line0 + k}" if line0 is not None else f"{name} sample {k}"


def _explain_bad_cell(path: Path, exc: IdentificationError) -> CalibrationError:
    """Name the column of a non-numeric cell that ``read_csv_columns`` reported by line only."""
    m = re.search(r"line (\d+)", str(exc))
    if m and "not a number" in str(exc):
        line_no = int(m[1])
        rows = list(csv.reader(path.read_text().splitlines()))
        lines = path.read_text().splitlines()
        header_idx = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
        names = [c.strip() for c in rows[header_idx]]
        cells = rows[line_no - 1]
        for name, cell in zip(names, cells, strict=False):
            try:
                float(cell)
            except ValueError:
                return CalibrationError(
                    f"{path.name} line {line_no}, column {name}: {cell!r} is not a number"
                )
    return CalibrationError(str(exc))


def load_log(path: str | Path, angle_column: str | None = None) -> CalibrationLog:
    """Read and check a run CSV; see the module docstring for the columns."""
    path = Path(path)
    try:
        cols, header = read_csv_columns(path)
    except IdentificationError as exc:
        raise _explain_bad_cell(path, exc) from None
    line0 = int(header.get("first_data_line", 2))
    meta = {"file": str(path), "header": {k: v for k, v in header.items()}}
    return from_columns(
        cols, path.name, header.get("dt"), header.get("chamber", 0), line0, angle_column, meta
    )


def from_columns(
    cols: dict[str, np.ndarray],
    name: str,
    dt_header: float | None,
    chamber: int,
    line0: int | None = None,
    angle_column: str | None = None,
    meta: dict[str, Any] | None = None,
) -> CalibrationLog:
    """Check CSV-unit columns (s, deg, kPa) and build a :class:`CalibrationLog`."""
    if TIME_COLUMN not in cols:
        raise CalibrationError(f"{name}: column {TIME_COLUMN} missing; columns: {', '.join(cols)}")
    angle_column = angle_column or (ANGLE_COLUMN if ANGLE_COLUMN in cols else None)
    if angle_column is None:
        if "angle_deg" not in cols or "direction_deg" not in cols:
            raise CalibrationError(
                f"{name}: column {ANGLE_COLUMN} missing (nor angle_deg with direction_deg);"
                f" columns: {', '.join(cols)}"
            )
    elif angle_column not in cols:
        raise CalibrationError(f"{name}: column {angle_column} missing; columns: {', '.join(cols)}")
    has_valves = all(c in cols for c in VALVE_COLUMNS)
    has_p = all(c in cols for c in PRESSURE_COLUMNS)
    if not (has_valves or has_p):
        missing = [c for c in (*VALVE_COLUMNS, *PRESSURE_COLUMNS) if c not in cols]
        raise CalibrationError(
            f"{name}: no inputs to replay: column(s) {', '.join(missing[:3])}... missing (need"
            " valve0..valve5 or p0_kpa..p5_kpa)"
        )
    n = cols[TIME_COLUMN].size
    if n < 2:  # a header-only log (a run stopped before its first period)
        raise CalibrationError(f"{name} has {n} samples; allowed: a log of at least 2")
    # a rig repeats its last reading when no new one arrived (fresh = 0): such rows still carry
    # the commanded valve states but no measurement, so only fresh rows are checked and fitted
    valid = np.ones(n, dtype=bool)
    if "fresh" in cols:
        valid = np.nan_to_num(cols["fresh"], nan=1.0) != 0
        valid[0] = True  # the reset's sample
    rows = np.flatnonzero(valid)
    needed = [TIME_COLUMN, *([angle_column] if angle_column else ["angle_deg", "direction_deg"])]
    for c in needed:
        bad = ~np.isfinite(cols[c][rows])
        if bad.any():
            k = int(rows[np.argmax(bad)])
            raise CalibrationError(f"{_where(name, line0, k)}, column {c}: value is not finite")
    for c in VALVE_COLUMNS if has_valves else ():
        bad = ~np.isfinite(cols[c])
        if bad.any():
            k = int(np.argmax(bad))
            raise CalibrationError(f"{_where(name, line0, k)}, column {c}: value is not finite")
    if n < MIN_SAMPLES:
        raise CalibrationError(f"{name}: {n} samples; too short, need at least {MIN_SAMPLES}")
    t_raw = cols[TIME_COLUMN]
    gaps = np.diff(rows)  # periods between consecutive fresh rows
    dts_all = np.diff(t_raw[rows])
    if np.any(dts_all <= 0):
        k = int(rows[np.argmax(dts_all <= 0) + 1])
        raise CalibrationError(
            f"{_where(name, line0, k)}, column {TIME_COLUMN}: time not increasing"
        )
    dts = dts_all / gaps
    ts = float(np.median(dts))
    if dt_header is not None:
        if not (dt_header > 0 and abs(dt_header - ts) <= JITTER_TOL * dt_header):
            raise CalibrationError(
                f"{name}: control period {dt_header:g} s in the header but the column"
                f" {TIME_COLUMN} steps by {ts:g} s; allowed: equal within {JITTER_TOL:.0%}"
            )
        ts = float(dt_header)
    # a rig's samples carry the board's clock: they jitter and, when the host loop overruns,
    # drift from k * dt; the replay runs on that clock, so only gaps (no sample for longer
    # than MAX_GAP_S) are refused
    gap = np.flatnonzero(dts_all > MAX_GAP_S)
    if gap.size:
        i = int(gap[0])
        raise CalibrationError(
            f"{_where(name, line0, int(rows[i + 1]))}, column {TIME_COLUMN}: no sample for"
            f" {dts_all[i]:g} s; allowed: at most {MAX_GAP_S:g} s (a paused or cut log)"
        )
    # stale rows repeat an old time: placed between their fresh neighbours
    t = np.interp(np.arange(n), rows, t_raw[rows])
    if not 0 <= int(chamber) < N_CHAMBERS:
        raise CalibrationError(f"{name}: chamber {chamber} in the header; allowed: 0..5")
    if angle_column:
        angle = cols[angle_column] * (math.pi / 180.0 if angle_column.endswith("_deg") else 1.0)
    else:
        away = int(chamber) * CHAMBER_SPACING_RAD + math.pi
        a, d = np.radians(cols["angle_deg"]), np.radians(cols["direction_deg"])
        angle = a * np.cos(d - away)
    perp = None
    if "angle_deg" in cols and "direction_deg" in cols:
        a, d = np.radians(cols["angle_deg"]), np.radians(cols["direction_deg"])
        away = int(chamber) * CHAMBER_SPACING_RAD + math.pi
        perp = np.nan_to_num(a * np.sin(d - away))  # positive: counter-clockwise of the plane
    since = changes = None
    if SINCE_COLUMN in cols:
        since = cols[SINCE_COLUMN] - t[0]
        changes = cols.get(CHANGES_COLUMN)
    angle_t = t - t[0]
    age = cols.get(AGE_COLUMN)
    age_median = None
    if age is not None and np.all(np.isfinite(age[rows])):
        # each fresh row's angle was measured age before the row's time: its varying part is
        # placed on the clock, its median stays in the fitted sensor latency (and is reported)
        age_median = float(np.median(age[rows]))
        angle_t = angle_t - (age - age_median)
    valves = None
    if has_valves:
        valves = np.column_stack([cols[c] for c in VALVE_COLUMNS])
        bad = ~np.isin(valves, (1, 2, 3))
        if bad.any():
            k, j = (int(x) for x in np.argwhere(bad)[0])
            raise CalibrationError(
                f"{_where(name, line0, k)}, column {VALVE_COLUMNS[j]}: {valves[k, j]:g};"
                " allowed: 1 inflate, 2 hold, 3 exhaust"
            )
        valves = valves.astype(np.int8)
    pressure = None
    if has_p:
        pressure = np.column_stack([cols[c] for c in PRESSURE_COLUMNS]) * 1e3
        if not has_valves:
            bad = ~np.isfinite(pressure)
            if bad.any():
                k, j = (int(x) for x in np.argwhere(bad)[0])
                raise CalibrationError(
                    f"{_where(name, line0, k)}, column {PRESSURE_COLUMNS[j]}: value is not finite"
                )
    starts = np.zeros(0, dtype=int)
    if valves is not None:
        inflating = valves[:, int(chamber)] == 1
        starts = np.flatnonzero(inflating & ~np.concatenate(([False], inflating[:-1])))
        if starts.size and starts.size < MIN_CYCLES:
            raise CalibrationError(
                f"{name}: {starts.size} inflate cycle(s) of chamber {chamber} in column"
                f" valve{chamber}; too short, need at least {MIN_CYCLES} (fit and validation)"
            )
    return CalibrationLog(
        name, ts, int(chamber), t - t[0], angle, valves, pressure, starts,
        line0 if line0 is not None else 2, valid, dict(meta or {}), since, changes, angle_t,
        perp, age_median, float(np.max(np.abs(dts - ts))),
    )  # fmt: skip


def from_record(record: Any) -> CalibrationLog:
    """A :class:`CalibrationLog` from a ``twin.experiments.runlog.RunRecord`` (SI attributes)."""
    cols: dict[str, np.ndarray] = {
        TIME_COLUMN: np.asarray(record.t_s, dtype=float),
        ANGLE_COLUMN: np.degrees(np.asarray(record.signed_angle_rad, dtype=float)),
        "angle_deg": np.degrees(np.asarray(record.angle_rad, dtype=float)),
        "direction_deg": np.degrees(np.asarray(record.direction_rad, dtype=float)),
    }
    cols["fresh"] = np.asarray(record.fresh, dtype=float)
    cols[AGE_COLUMN] = np.asarray(record.sample_age_s, dtype=float)
    for col, attr in ((SINCE_COLUMN, "valves_since_s"), (CHANGES_COLUMN, "valve_changes")):
        if getattr(record, attr, None) is not None:
            cols[col] = np.asarray(getattr(record, attr), dtype=float)
    for i in range(N_CHAMBERS):
        cols[VALVE_COLUMNS[i]] = np.asarray(record.valve_state, dtype=float)[:, i]
        cols[PRESSURE_COLUMNS[i]] = np.asarray(record.pressure_pa, dtype=float)[:, i] * 1e-3
    return from_columns(cols, "run record", float(record.dt), int(record.chamber), None)
