"""The controllers package stays numpy + standard library only (no mujoco, serial, rerun, scipy)."""

from __future__ import annotations

import json
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

import controllers

FORBIDDEN = ("mujoco", "serial", "rerun", "scipy", "twin", "matplotlib")


def test_import_every_module_without_heavy_dependencies() -> None:
    names = sorted(f"controllers.{m.name}" for m in pkgutil.iter_modules(controllers.__path__))
    assert {"controllers.smc", "controllers.pid", "controllers.bench"} <= set(names)
    code = (
        "import importlib, json, sys\n"
        f"for n in {names!r}: importlib.import_module(n)\n"
        f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r})))\n"
    )
    root = str(Path(controllers.__file__).resolve().parent.parent)
    env = {**os.environ, "PYTHONPATH": root}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
