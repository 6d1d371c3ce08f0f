"""A new user's walk through the README's command blocks, run as written, in a fresh tmp folder,
against the virtual rig where a block says so (tests/test_readme_*.py, one file per part so that
the parts run side by side under pytest-xdist).

Only placeholders are substituted, each as the README explains it: ``runs/<command>-<time>`` is
the newest such folder the walk made, ``/dev/pts/N`` the pty ``twin emulate`` printed,
``other.csv`` a log from another tool (written here from the walk's identification log, with
the columns the command names). ``twin emulate`` runs in the background (terminal 1) until its
block is done; a command that serves until Ctrl-C (``--serve``) gets Ctrl-C once it says it is
serving. ``twin view`` without a display must refuse in one line and name ``--serve``, which is
then run. A command that fails fails the test, with its output.
"""

from __future__ import annotations

import csv
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TIMEOUT_S = 600


def section(title: str) -> str:
    text = README.read_text()
    start = text.index(f"\n## {title}")
    end = text.find("\n## ", start + 4)
    return text[start : end if end > 0 else len(text)]


def bash_blocks(text: str) -> list[str]:
    return re.findall(r"```bash\n(.*?)```", text, flags=re.S)


def commands(block: str) -> list[list[str]]:
    """The commands of a bash block: continuation lines joined, comments dropped."""
    joined = re.sub(r"\\\n\s*", " ", block)
    out = []
    for line in joined.splitlines():
        argv = shlex.split(line, comments=True)
        if argv:
            out.append(argv)
    return out


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    return {**env, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}


class Walk:
    """A new user's shell in ``folder``: terminal 1 (the emulator) and terminal 2."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.pty: str | None = None
        self.emulator: subprocess.Popen | None = None
        self.log: list[str] = []

    # -- placeholders ----------------------------------------------------------------------
    def newest(self, command: str, holding: str = "") -> str:
        """The newest runs/<command>-* folder (that holds ``holding``, if given)."""
        found = sorted(
            (p for p in (self.folder / "runs").glob(f"{command}-*") if (p / holding).exists()),
            key=lambda p: p.stat().st_mtime,
        )
        assert found, f"no runs/{command}-* folder with {holding!r} for runs/{command}-<time>"
        return str(found[-1].relative_to(self.folder))

    def substitute(self, arg: str) -> str:
        arg = re.sub(
            r"runs/(\w+)-<time>(/[\w.]+)?",
            lambda m: self.newest(m.group(1), (m.group(2) or "/").lstrip("/")) + (m.group(2) or ""),
            arg,
        )
        if re.fullmatch(r"/dev/pts/\d+", arg):
            assert self.pty, "a rig command before `twin emulate` printed its pty"
            return self.pty
        if arg == "other.csv" and not (self.folder / arg).exists():
            self.write_other_csv(self.folder / arg)
        return arg

    def write_other_csv(self, path: Path) -> None:
        """A log from another tool: time t_s [s], input u_kpa [kPa], output y_deg [deg]."""
        src = self.folder / self.newest("identify", "timeseries.csv") / "timeseries.csv"
        with open(src, newline="") as fh:
            rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t_s", "u_kpa", "y_deg"])
            for r in rows:
                w.writerow([r["time_s"], r["p0_kpa"], r["signed_angle_deg"]])

    # -- running ---------------------------------------------------------------------------
    def argv(self, argv: list[str]) -> list[str]:
        assert argv[0] == "twin", f"not a twin command: {argv}"
        return [sys.executable, "-m", "twin.cli", *(self.substitute(a) for a in argv[1:])]

    def run(self, argv: list[str]) -> None:
        if argv[1] == "emulate":
            return self.start_emulator(argv)
        if argv[1] == "view":
            return self.view(argv)
        if "--serve" in argv:
            return self.serve(argv, "still serving")
        t0 = time.monotonic()
        p = subprocess.run(
            self.argv(argv), cwd=self.folder, env=_env(), capture_output=True, text=True,
            timeout=TIMEOUT_S,
        )  # fmt: skip
        self.log.append(f"{time.monotonic() - t0:6.1f} s  rc {p.returncode}  {shlex.join(argv)}")
        assert p.returncode == 0, f"{shlex.join(argv)} -> {p.returncode}\n{p.stdout}\n{p.stderr}"

    def start_emulator(self, argv: list[str]) -> None:
        self.stop_emulator()
        self.emulator = subprocess.Popen(
            self.argv(argv), cwd=self.folder, env=_env(), stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL, text=True,
        )  # fmt: skip
        line = self.emulator.stdout.readline().strip()
        assert line.startswith("/dev/"), f"twin emulate printed {line!r}, not its device path"
        self.pty = line
        self.log.append(f"         emulator on {line}  {shlex.join(argv)}")

    def stop_emulator(self) -> None:
        if self.emulator is not None:
            self.emulator.send_signal(signal.SIGINT)
            try:
                self.emulator.wait(timeout=30)
            except subprocess.TimeoutExpired:  # pragma: no cover
                self.emulator.kill()
            self.emulator = None
            self.pty = None

    def serve(self, argv: list[str], ready: str, extra: list[str] = ()) -> str:
        """Run a command that serves until Ctrl-C; Ctrl-C once it prints ``ready``."""
        t0 = time.monotonic()
        p = subprocess.Popen(
            self.argv(argv) + list(extra), cwd=self.folder, env=_env(), stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        lines: list[str] = []
        seen = threading.Event()

        def read() -> None:
            for ln in p.stdout:
                lines.append(ln)
                if ready in ln:
                    seen.set()

        threading.Thread(target=read, daemon=True).start()
        try:
            ok = seen.wait(TIMEOUT_S)
            url = next(
                (m.group(0) for ln in lines for m in [re.search(r"http://\S+", ln)] if m), ""
            )
            if ok and url:  # the viewer answers (its server may start a moment after the URL)
                for attempt in range(60):
                    try:
                        with urllib.request.urlopen(url, timeout=30) as r:
                            assert r.status == 200
                        break
                    except OSError:
                        if attempt == 59:
                            raise
                        time.sleep(0.5)
        finally:  # whatever happened, Ctrl-C it: nothing left serving after the test
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:  # pragma: no cover
                p.kill()
                p.wait()
        out = ""
        self.log.append(f"{time.monotonic() - t0:6.1f} s  rc {p.returncode}  {shlex.join(argv)}")
        text = "".join(lines)
        assert ok, f"{shlex.join(argv)} never said {ready!r}\n{out}\n{text}"
        assert p.returncode in (0, 130), f"{shlex.join(argv)} -> {p.returncode}\n{out}\n{text}"
        assert "Traceback" not in text, text
        return url

    def view(self, argv: list[str]) -> None:
        p = subprocess.run(
            self.argv(argv), cwd=self.folder, env=_env(), capture_output=True, text=True,
            timeout=120,
        )  # fmt: skip
        if "--serve" not in argv:  # no display here: one line that names the way without one
            assert p.returncode == 2 and "twin view --serve" in p.stderr, p.stderr
            assert len(p.stderr.strip().splitlines()) == 1, p.stderr
            self.log.append(f"         no display: {p.stderr.strip()}")
            self.serve(["twin", "view", "--serve", *argv[2:]], "http://")


def check_records(folder: Path) -> None:
    """Every CSV the walk wrote has one line ending, every status.json says completed."""
    import json

    for f in folder.rglob("*.csv"):
        if f.name == "other.csv":  # written here, as another tool would (csv's CRLF)
            continue
        assert b"\r" not in f.read_bytes(), f"{f} mixes line endings"
    for f in folder.rglob("status.json"):
        assert json.loads(f.read_text())["status"] == "completed", f


@pytest.fixture
def walk(tmp_path: Path):
    shutil.copytree(ROOT / "examples", tmp_path / "examples")  # what a fresh clone holds
    w = Walk(tmp_path)
    yield w
    w.stop_emulator()
    print("\n".join(w.log))


# The Quick start's first block in three groups, each run in a fresh folder by its own test file
# (so the groups run side by side under xdist), each holding what its placeholders need before
# them (an identify before runs/identify-<time>, a compare before runs/compare-<time>, tune
# before pid.json), in the README's order. Together: every command once (checked).
QUICK_START_GROUPS: dict[str, tuple[str, ...]] = {
    "twin": ("twin simulate", "twin model", "twin sweep", "twin trajectory"),
    "identify": ("twin identify", "twin calibrate"),
    "compare": ("twin compare", "twin tune", "twin view"),
}


def quick_start_group(argv: list[str]) -> str:
    """The group of a Quick start command (by its subcommand)."""
    head = " ".join(argv[:2])
    return next(g for g, heads in QUICK_START_GROUPS.items() if head in heads)


def run_group(walk: Walk, group: str) -> int:
    """Run, in README order, the Quick start's first block's commands of ``group``; returns
    how many ran."""
    block = bash_blocks(section("Quick start"))[0]
    argvs = [a for a in commands(block) if quick_start_group(a) == group]
    for argv in argvs:
        walk.run(argv)
    check_records(walk.folder)
    return len(argvs)


def run_blocks(walk: Walk, title: str, first: int = 0, last: int | None = None) -> int:
    """Run every command of the bash blocks ``first:last`` of the README section ``title``;
    returns how many blocks ran."""
    blocks = bash_blocks(section(title))[first:last]
    for block in blocks:
        for argv in commands(block):
            walk.run(argv)
    check_records(walk.folder)
    return len(blocks)
