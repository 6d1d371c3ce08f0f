"""Runs that end honestly: a signal at any moment, a failed write (a file-size limit standing in
for a full disk). Every command runs as a subprocess in the test's tmp folder."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # twin commands in other processes, signalled at start-up

ROOT = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def _twin(*argv: str) -> list[str]:
    return [sys.executable, "-m", "twin.cli", *argv]


def _children(pid: int) -> set[int]:
    """Live processes whose parent is ``pid`` (from /proc)."""
    out = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.add(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_a_failed_write_is_a_failed_run(tmp_path: Path) -> None:
    limit = 200 * 1024  # run.rrd of this run is ~220 kB, the other files a few kB

    def cap() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    p = subprocess.run(
        _twin("simulate", "--out", "run", "--duration-s", "1"),
        cwd=tmp_path, env=_env(), preexec_fn=cap, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert p.returncode == 2, p.stderr
    assert "File too large" in p.stderr and "run.rrd" in p.stderr
    assert "Traceback" not in p.stderr
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    assert status["status"] == "failed" and "run.rrd" in status["reason"]
    assert not (tmp_path / "run" / "run.rrd").exists()  # no truncated recording left


@pytest.mark.parametrize("delay_s", [0.0, 0.01, 0.1, 0.3, 0.8, 1.5, 3.0, 5.0])
def test_sigint_at_any_moment_of_start_up_is_one_line(tmp_path: Path, delay_s: float) -> None:
    # counted from twin's first line (its SIGTERM handler appears in /proc): before it, the
    # interpreter's own start (site, the venv's path hooks; ~50 ms idle, seconds under load)
    # ends on a signal in Python's own words
    p = subprocess.Popen(
        _twin("simulate", "--out", "run", "--no-rrd"),
        cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    _wait_until_catching(p.pid, signal.SIGTERM)
    time.sleep(delay_s)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert "Traceback" not in err and "Error" not in err, err
    if p.returncode == 0:  # finished before the signal
        return
    assert p.returncode == 130, err
    assert err.strip().splitlines()[-1].endswith("interrupted by SIGINT (Ctrl-C)"), err
    status = tmp_path / "run" / "status.json"
    if status.exists():
        assert json.loads(status.read_text())["status"] == "interrupted"


def _wait_until_catching(pid: int, sig: int, timeout_s: float = 60.0) -> None:
    """Until process ``pid`` has a handler for ``sig`` (SigCgt in /proc/PID/status)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        try:
            status = Path(f"/proc/{pid}/status").read_text()
        except OSError:
            return  # ended
        caught = int(
            next(ln for ln in status.splitlines() if ln.startswith("SigCgt:")).split()[1], 16
        )
        if caught >> (sig - 1) & 1:
            return
        time.sleep(0.002)
    pytest.fail(f"process {pid} never caught signal {sig}")


def _wait_for_workers(p: subprocess.Popen, n: int, timeout_s: float = 240.0) -> set[int]:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        kids = _children(p.pid)
        if len(kids) >= n:
            return kids
        if p.poll() is not None:
            break
        time.sleep(0.1)
    pytest.fail(f"no {n} workers seen (rc {p.poll()})")


@pytest.mark.slow
@pytest.mark.parametrize("command", ["robustness", "calibrate"])
def test_sigterm_ends_the_workers_and_marks_the_run_interrupted(tmp_path: Path, command) -> None:
    if command == "calibrate":  # a log to calibrate on: the twin's own identification run
        subprocess.run(
            _twin("identify", "--out", "log", "--no-rrd", "--cycles", "4"),
            cwd=tmp_path, env=_env(), check=True, capture_output=True, timeout=300,
        )  # fmt: skip
        argv = ("calibrate", "--data", "log/timeseries.csv", "--starts", "2", "--workers", "2")
    else:
        # far more draws than fit in the 60 s below: the study must stop, not finish its queue
        argv = ("robustness", "--draws", "5000", "--workers", "2", "--no-pid")
    p = subprocess.Popen(
        _twin(*argv, "--out", "run", "--no-rrd"),
        cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    workers = _wait_for_workers(p, 2)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143, err
    assert "Traceback" not in err, err
    assert err.strip().splitlines()[-1].endswith("interrupted by SIGTERM"), err
    t0 = time.monotonic()
    while any(_alive(w) for w in workers) and time.monotonic() - t0 < 10:
        time.sleep(0.1)
    assert not [w for w in workers if _alive(w)], "workers left behind"
    status = tmp_path / "run" / "status.json"
    if status.exists():  # a folder that held nothing else is removed
        s = json.loads(status.read_text())
        assert s["status"] == "interrupted" and s["reason"] == "interrupted by SIGTERM"
