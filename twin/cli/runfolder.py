"""Run folders: every command writes what it did where a person (and identification) can read it.

Layout of ``runs/<command>-<UTC time>/`` (or ``--out DIR``):

- ``timeseries.csv``: samples at the control period, units in the column names;
- ``metrics.json``: the deactuation metrics (names from ``twin.experiments.metrics``) and run facts;
- ``config.toml``: the full config used (``twin simulate --config`` reads it back);
- ``run.rrd``: the Rerun recording (``twin view`` opens it).
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any

from twin.experiments.runlog import RunRecord, write_json
from twin.physics.config import TwinConfig


def new_run_dir(command: str, out: str | Path | None = None, base: str | Path = "runs") -> Path:
    """``out`` if given, else a new ``base/<command>-<UTC timestamp>`` folder."""
    if out is not None:
        path = Path(out)
    else:
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%S%fZ")
        path = Path(base) / f"{command}-{stamp}"
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_run(
    folder: Path,
    run: RunRecord,
    metrics: dict[str, Any],
    cfg: TwinConfig | None,
    *,
    rrd: bool = True,
    name: str = "run",
) -> dict[str, Path]:
    """Write one run's files into ``folder``; returns what was written."""
    out: dict[str, Path] = {}
    out["timeseries"] = run.write_csv(folder / "timeseries.csv")
    out["metrics"] = write_json(folder / "metrics.json", metrics)
    if cfg is not None:
        (folder / "config.toml").write_text(cfg.to_toml())
        out["config"] = folder / "config.toml"
    if rrd:
        from twin import viz

        out["recording"] = viz.record_run(folder / "run.rrd", run, name=name)
    return out
