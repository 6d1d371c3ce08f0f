"""Identification data from a run CSV (``twin.experiments.runlog.RunRecord.write_csv``) or a record.

The CSV names its units in the column names (``_deg``, ``_kpa``, ``_s``); everything returned is
SI (s, rad, Pa). Problems raise :class:`IdentificationError` with a one-line message.
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from twin.experiments.runlog import PRESSURE_COLUMNS, SCALAR_COLUMNS, VALVE_COLUMNS, RunRecord
from twin.ident.data import IdentData, IdentificationError
from twin.ident.regressors import required_samples

DEFAULT_OUTPUT_COLUMN = "signed_angle_deg"
TIME_COLUMN = "time_s"
# Timing error tolerated as uniform sampling, as a fraction of the sample time.
DEFAULT_JITTER_TOL = 0.01
# Longest log read [samples]: twin.physics.config.MAX_SAMPLES, the longest run a command takes
# (5.5 h at 20 ms); 1e6 rows of 30 columns are 240 MB as floats.
MAX_LOG_SAMPLES = 1_000_000
_HEADER = re.compile(
    r"control period\s+(?P<dt>[-+0-9.eE]+)\s*s;\s*chamber\s+(?P<ch>\d+);"
    r"\s*release sample\s+(?P<rel>\d+)"
)
_TO_SI = {"_deg": math.pi / 180.0, "_kpa": 1e3, "_rad": 1.0, "_pa": 1.0, "_s": 1.0}


def default_input_column(chamber: int) -> str:
    return f"p{int(chamber)}_kpa"


def si_scale(column: str) -> float:
    """Factor from the column's file unit (by name suffix) to SI; 1 for unitless columns."""
    for suffix, f in _TO_SI.items():
        if column.endswith(suffix):
            return f
    return 1.0


def read_csv_columns(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """All columns of a run CSV in the file's units, and the header comment's fields.

    Streamed: a first pass counts the rows (one longer than ``MAX_LOG_SAMPLES`` is refused before
    anything is stored), the second fills one float array row by row.
    """
    path = Path(path)
    if not path.is_file():
        what = "is a directory" if path.is_dir() else "does not exist"
        raise IdentificationError(f"log file {str(path)!r} {what}; allowed: a run CSV")
    header: dict[str, Any] = {}
    try:
        with path.open(newline="") as fh:
            body_start, rows = 0, 0
            for line in fh:
                if rows == 0 and line.startswith("#"):
                    m = _HEADER.search(line)
                    if m:
                        header = {"dt": float(m["dt"]), "chamber": int(m["ch"]),
                                  "release": int(m["rel"])}  # fmt: skip
                    body_start += 1
                elif line.strip():
                    rows += 1
            if rows - 1 > MAX_LOG_SAMPLES:
                raise IdentificationError(
                    f"log file {str(path)!r} has {rows - 1} samples; allowed: at most"
                    f" {MAX_LOG_SAMPLES} (the longest run a command takes; split the log)"
                )
            fh.seek(0)
            for _ in range(body_start):
                fh.readline()
            reader = csv.reader(fh)
            names = next((r for r in reader if r), None)
            if names is None:
                raise IdentificationError(f"log file {str(path)!r} has no header row")
            names = [c.strip() for c in names]
            values = np.full((max(rows - 1, 0), len(names)), np.nan)
            i = 0
            for r in reader:
                if not r:
                    continue
                _fill(values, i, r, names, path.name, body_start + 2 + i)
                i += 1
    except UnicodeDecodeError:
        raise IdentificationError(
            f"log file {str(path)!r} is not text (binary?); allowed: a run CSV"
        ) from None
    header["first_data_line"] = body_start + 2
    values = values[:i]
    return {n: values[:, j] for j, n in enumerate(names)}, header


def _fill(values: np.ndarray, i: int, r: list[str], names: list[str], name: str, line: int):
    if len(r) != len(names):
        raise IdentificationError(f"{name} line {line}: {len(r)} fields, header has {len(names)}")
    for j, x in enumerate(r):
        try:
            values[i, j] = float(x)
        except ValueError:
            raise IdentificationError(
                f"{name} line {line}, column {names[j]}: {x!r} is not a number"
            ) from None


def record_columns(record: RunRecord) -> dict[str, np.ndarray]:
    """The columns of a ``RunRecord``, already in SI, under the CSV column names."""
    cols: dict[str, np.ndarray] = {
        name: np.asarray(getattr(record, attr), dtype=float) for name, attr, _ in SCALAR_COLUMNS
    }
    p = np.asarray(record.pressure_pa, dtype=float)
    for i, name in enumerate(PRESSURE_COLUMNS[: p.shape[1]]):
        cols[name] = p[:, i]
    v = np.asarray(record.valve_state)
    for i, name in enumerate(VALVE_COLUMNS[: v.shape[1]]):
        cols[name] = v[:, i].astype(float)
    for name, sig in record.controller_signals.items():
        cols[name] = np.asarray(sig, dtype=float)
    return cols


def load_log(
    path: str | Path,
    output_column: str = DEFAULT_OUTPUT_COLUMN,
    input_column: str | None = None,
    chamber: int | None = None,
    resample: bool = False,
    orders: tuple[int, int, int] | None = None,
    jitter_tol: float = DEFAULT_JITTER_TOL,
    time_column: str = TIME_COLUMN,
) -> IdentData:
    """Load a run CSV for identification; returns SI data (t [s], u [Pa], y [rad]).

    ``time_column`` names the time column of a log from another tool (unit from its suffix).

    ``input_column`` defaults to ``p{chamber}_kpa`` with ``chamber`` from the file's header comment
    (0 without one). ``orders`` (n, m, delay), if given, checks that there are enough samples.
    Sampling must be uniform within ``jitter_tol`` * Ts unless ``resample`` interpolates it to Ts.
    """
    cols, header = read_csv_columns(path)
    scale = {c: si_scale(c) for c in cols}
    cols = {c: v * scale[c] for c, v in cols.items()}
    if time_column != TIME_COLUMN:
        if time_column not in cols:
            raise IdentificationError(
                f"time column {time_column} not in {Path(path).name}; columns there:"
                f" {', '.join(cols)}"
            )
        cols[TIME_COLUMN] = cols[time_column]
    line0 = int(header.get("first_data_line", 2))
    ch = header.get("chamber", 0) if chamber is None else chamber
    return _build(
        cols,
        str(Path(path).name),
        header.get("dt"),
        int(ch),
        output_column,
        input_column,
        resample,
        orders,
        jitter_tol,
        line0,
        {"file": str(path), "header": header},
    )


def from_record(
    record: RunRecord,
    output_column: str = DEFAULT_OUTPUT_COLUMN,
    input_column: str | None = None,
    resample: bool = False,
    orders: tuple[int, int, int] | None = None,
    jitter_tol: float = DEFAULT_JITTER_TOL,
) -> IdentData:
    """Identification data from a ``RunRecord`` (SI attributes), checked as a CSV is."""
    return _build(
        record_columns(record),
        "run record",
        float(record.dt),
        int(record.chamber),
        output_column,
        input_column,
        resample,
        orders,
        jitter_tol,
        None,
        {"record": True},
    )


def _build(
    cols: dict[str, np.ndarray],
    where: str,
    dt_hint: float | None,
    chamber: int,
    output_column: str,
    input_column: str | None,
    resample: bool,
    orders: tuple[int, int, int] | None,
    jitter_tol: float,
    line0: int | None,
    source: dict[str, Any],
) -> IdentData:
    in_col = default_input_column(chamber) if input_column is None else input_column
    wanted = [TIME_COLUMN, in_col, output_column]
    missing = [c for c in wanted if c not in cols]
    if missing:
        raise IdentificationError(
            f"column(s) {', '.join(missing)} not in {where}; columns there: {', '.join(cols)}"
        )
    for c in wanted:
        bad = ~np.isfinite(cols[c])
        kind = "NaN" if np.all(np.isnan(cols[c][bad])) else "NaN or infinite"
        if bad.any():
            k = int(np.argmax(bad))
            at = f"sample {k}" + ("" if line0 is None else f", file line {line0 + k}")
            hint = "; choose another input column" if c == in_col else ""
            raise IdentificationError(
                f"column {c} in {where} has {int(bad.sum())} {kind} values (first at {at}){hint}"
            )
    t, u, y = cols[TIME_COLUMN], cols[in_col], cols[output_column]
    if t.size < 2:
        raise IdentificationError(f"{where} has {t.size} samples; need at least 2")
    dts = np.diff(t)
    if np.any(dts <= 0):
        k = int(np.argmax(dts <= 0))
        raise IdentificationError(f"time in {where} does not increase at sample {k + 1}")
    ts = float(dt_hint) if dt_hint else float(np.median(dts))
    jitter = dts - ts
    max_jit = float(np.max(np.abs(jitter)))
    valve_col = f"valve{chamber}"
    valve = cols.get(valve_col)
    if max_jit > jitter_tol * ts:
        if not resample:
            raise IdentificationError(
                f"non-uniform sampling in {where}: Ts = {ts:.6g} s, max |diff(t) - Ts| ="
                f" {max_jit:.3g} s, std {float(np.std(jitter)):.3g} s; pass resample=True"
                " (--resample) to interpolate to Ts"
            )
        t_new = t[0] + ts * np.arange(math.floor((t[-1] - t[0]) / ts + 1e-9) + 1)
        u = np.interp(t_new, t, u)
        y = np.interp(t_new, t, y)
        if valve is not None:
            # Valve states are discrete: take the state last commanded at or before each time.
            valve = valve[np.clip(np.searchsorted(t, t_new, side="right") - 1, 0, t.size - 1)]
        source = dict(source, resampled={"from_samples": int(t.size), "max_jitter_s": max_jit})
        t = t_new
    if orders is not None:
        need = required_samples(*orders)
        if t.size < need:
            n, m, d = orders
            raise IdentificationError(
                f"{where} has {t.size} samples, too few for orders (n={n}, m={m}, delay={d});"
                f" need at least {need}"
            )
    starts = np.zeros(0, dtype=int)
    if valve is not None and in_col == default_input_column(chamber):
        inflating = valve == 1
        starts = np.flatnonzero(inflating & ~np.concatenate(([False], inflating[:-1])))
    source = dict(
        source,
        input_column=in_col,
        output_column=output_column,
        chamber=chamber,
        samples=int(t.size),
        max_jitter_s=max_jit,
    )
    return IdentData(t, u, y, ts, starts, source)
