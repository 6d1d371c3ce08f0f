"""Console output of the ``twin`` commands: JSON on stdout, progress lines beside it."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable, Iterator
from typing import Any, TypeVar

from tqdm import tqdm

from twin.experiments.runlog import json_default


def print_json(obj: object) -> None:
    """``obj`` as indented JSON on stdout (numpy arrays and scalars as lists and numbers)."""
    json.dump(obj, sys.stdout, indent=2, default=json_default)
    sys.stdout.write("\n")


def say(args: argparse.Namespace, text: str) -> None:
    """Human-readable progress: stdout normally, stderr when stdout carries JSON."""
    print(text, file=sys.stderr if getattr(args, "json", False) else sys.stdout, flush=True)


def progress(text: str) -> None:
    """A progress line on stderr (stdout carries the table or the JSON)."""
    print(text, file=sys.stderr, flush=True)


T = TypeVar("T")


def bars_enabled(args: argparse.Namespace | None = None) -> bool:
    """Progress bars only on a terminal and never with ``--json``."""
    if args is not None and getattr(args, "json", False):
        return False
    return sys.stderr.isatty()


def progress_bar(
    items: Iterable[T], *, total: int | None = None, desc: str = "", args: Any = None
) -> Iterator[T]:
    """``items`` with a progress bar on stderr when ``bars_enabled(args)``; plain otherwise."""
    if not bars_enabled(args):
        yield from items
        return
    yield from tqdm(items, total=total, desc=desc, file=sys.stderr, leave=False, dynamic_ncols=True)


class _TrackedPlant:
    """A plant whose ``advance`` also moves a progress bar (everything else passes through)."""

    def __init__(self, plant: Any, bar: Any) -> None:
        self._plant = plant
        self._bar = bar

    def advance(self, *a: Any, **kw: Any) -> Any:
        out = self._plant.advance(*a, **kw)
        self._bar.update(1)
        return out

    def close(self) -> None:
        self._bar.close()
        self._plant.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._plant, name)


def track_plant(plant: Any, total: int | None, desc: str, args: Any = None) -> Any:
    """``plant`` with a progress bar of its control periods (``total`` expected) on stderr when
    ``bars_enabled(args)``; the plant itself otherwise."""
    if not bars_enabled(args):
        return plant
    bar = tqdm(
        total=total, desc=desc, unit="period", file=sys.stderr, leave=False, dynamic_ncols=True
    )
    return _TrackedPlant(plant, bar)


def job_progress(total: int, desc: str, args: Any = None):
    """A ``progress(text)`` callback for job runners: a bar of finished jobs on a terminal, the
    plain progress lines otherwise."""
    if not bars_enabled(args):
        return progress
    bar = tqdm(total=total, desc=desc, unit="run", file=sys.stderr, dynamic_ncols=True)

    def step(text: str) -> None:
        bar.set_postfix_str(text.strip(), refresh=False)
        bar.update(1)
        if bar.n >= total:
            bar.close()

    return step
