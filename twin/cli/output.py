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
