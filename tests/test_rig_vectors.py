"""The firmware core in C++ (system g++) against the vectors produced by the Python reference."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VECTORS = ROOT / "tests" / "vectors"
FIRMWARE = ROOT / "firmware"

sys.path.insert(0, str(VECTORS))
import generate  # noqa: E402


def test_vectors_are_current() -> None:
    for name, text in generate.render_all().items():
        on_disk = (VECTORS / name).read_text()
        assert on_disk == text, (
            f"{name} is stale: run PYTHONPATH=. python tests/vectors/generate.py"
        )


@pytest.mark.skipif(
    shutil.which("g++") is None, reason="g++ not installed: C++ firmware tests skipped"
)
def test_firmware_core_compiles_and_matches_vectors(tmp_path: Path) -> None:
    exe = tmp_path / "test_rig_core"
    sources = sorted(str(p) for p in (FIRMWARE / "tests").glob("*.cpp"))
    sources += sorted(str(p) for p in (FIRMWARE / "softtwin_rig").glob("*.c*"))  # .c as C++
    cmd = ["g++", "-std=c++17", "-Wall", "-Wextra", "-Werror", "-O1",
           f"-I{FIRMWARE / 'softtwin_rig'}", *sources, "-o", str(exe)]  # fmt: skip
    build = subprocess.run(cmd, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe), str(VECTORS)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "0 failures" in run.stdout


@pytest.mark.skipif(shutil.which("g++") is None, reason="g++ not installed: sketch check skipped")
def test_sketch_compiles_against_mock_arduino(tmp_path: Path) -> None:
    """The .ino as C++ with a stub Arduino.h: catches typos without an AVR toolchain."""
    ino = FIRMWARE / "softtwin_rig" / "softtwin_rig.ino"
    src = tmp_path / "sketch.cpp"
    src.write_text(
        '#include "Arduino.h"\n' + ino.read_text() + "\nint main() { setup(); loop(); }\n"
    )
    sources = [str(src), *sorted(str(p) for p in (FIRMWARE / "softtwin_rig").glob("*.c*"))]
    cmd = ["g++", "-std=c++17", "-Wall", "-Werror", f"-I{FIRMWARE / 'tests' / 'mock'}",
           f"-I{FIRMWARE / 'softtwin_rig'}", *sources, "-o", str(tmp_path / "sketch")]  # fmt: skip
    build = subprocess.run(cmd, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
