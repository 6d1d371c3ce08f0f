"""Run folders: every command writes what it did where a person (and identification) can read it.

Layout of ``runs/<command>-<UTC time>/`` (or ``--out DIR``):

- ``timeseries.csv``: samples at the control period, units in the column names;
- ``metrics.json``: the deactuation metrics (names from ``twin.experiments.metrics``) and run facts;
- ``config.toml``: the full config used (``twin simulate --config`` reads it back);
- ``run.rrd``: the Rerun recording (``twin view`` opens it);
- ``status.json``: ``running`` while the command works, then ``completed``, ``failed`` or
  ``interrupted`` (SIGINT, SIGTERM), with the reason. A command that fails before writing
  anything leaves no folder behind.

``twin.cli.main`` opens a session per command (:func:`begin`, :func:`finish`), so every command
that calls :func:`new_run_dir` gets the rules: ``--out`` into a non-empty folder is refused unless
``--overwrite``, and the status file is kept.
"""

from __future__ import annotations

import datetime as _dt
import json
import shutil
import sys
from pathlib import Path
from typing import Any

from twin.experiments.runlog import RunRecord, write_json
from twin.physics.config import TwinConfig

STATUS_FILE = "status.json"


class RunFolderError(ValueError):
    """``--out`` cannot be used (one-line message)."""


class _Session:
    def __init__(self) -> None:
        self.command = ""
        self.overwrite = False
        # (folder, it existed before, the highest parent this command created)
        self.created: list[tuple[Path, bool, Path]] = []


_SESSION = _Session()


def begin(command: str, overwrite: bool = False) -> None:
    """Start a command: folders made from now on belong to it."""
    _SESSION.command = command
    _SESSION.overwrite = overwrite
    _SESSION.created = []


def _write_status(folder: Path, status: str, **extra: Any) -> None:
    info = {"command": _SESSION.command, "status": status, "argv": sys.argv[1:], **extra}
    (folder / STATUS_FILE).write_text(json.dumps(info, indent=2) + "\n")


def _has_results(folder: Path) -> bool:
    return any(p.is_file() and p.name != STATUS_FILE for p in folder.rglob("*"))


def finish(ok: bool, reason: str = "", status: str = "failed") -> None:
    """End the command: mark its folders completed, or ``status`` (failed, interrupted) with the
    reason (a folder that holds nothing is removed)."""
    for folder, existed, top in _SESSION.created:
        if not folder.is_dir():
            continue
        try:
            if ok:
                _write_status(folder, "completed")
            elif not existed and not _has_results(folder):
                shutil.rmtree(folder, ignore_errors=True)
                _remove_empty_parents(folder, top)
            else:
                _write_status(folder, status, reason=reason)
        except OSError:  # a read-only folder: the error already went to the user
            pass
    _SESSION.created = []


def _remove_empty_parents(folder: Path, top: Path) -> None:
    p = folder.parent
    while p != top.parent and p.is_dir() and not any(p.iterdir()):
        p.rmdir()
        p = p.parent


def new_run_dir(command: str, out: str | Path | None = None, base: str | Path = "runs") -> Path:
    """``out`` if given, else a new ``base/<command>-<UTC timestamp>`` folder.

    Raises :class:`RunFolderError` if ``out`` is a file, a non-empty folder (without
    ``--overwrite``) or cannot be created or written.
    """
    if out is not None:
        path = Path(out)
        flag = f"--out {str(out)!r}"
    else:
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%S%fZ")
        path = Path(base) / f"{command}-{stamp}"
        flag = f"run folder {str(path)!r}"
    existed = path.exists()
    if existed and not path.is_dir():
        raise RunFolderError(f"{flag} is a file; allowed: a new or empty folder")
    if existed and any(path.iterdir()) and not _SESSION.overwrite:
        raise RunFolderError(
            f"{flag} is not empty; allowed: a new or empty folder, or add --overwrite"
        )
    top = path
    while not top.parent.exists():
        top = top.parent
    try:
        path.mkdir(parents=True, exist_ok=True)
        _SESSION.created.append((path, existed, top))
        _write_status(path, "running")
    except OSError as exc:
        raise RunFolderError(f"{flag} cannot be written ({exc.strerror})") from None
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
