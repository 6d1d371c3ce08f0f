"""Console output of the ``twin`` commands: JSON on stdout, progress lines beside it."""

from __future__ import annotations

import argparse
import json
import sys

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
