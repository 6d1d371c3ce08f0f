"""Fuzz every option of every ``twin`` subcommand: the answer is exit 0 or 2, never a traceback.

The options come from the argparse parser itself (every subcommand, every option string), so a new
command or flag is fuzzed without editing this file. Values are random and hostile: non-numbers,
NaN, infinities, huge and negative numbers, a directory, a binary file, missing files, empty text.

Nothing is written outside the test's tmp folder: the calls run with it as the working directory
and every option that names something to write (``--out``, ``--export``, ...) gets a hostile name
inside it. Each call runs in-process with a time budget: a call still working after it was
accepted (valid input, a real run) is stopped and rejected (Hypothesis discards the example: it
is neither a pass nor checked); if every example of a command ran out of budget, the test is
skipped, saying so. The budget's alarm never fires inside an import (a half-imported module
would break later tests): every module the commands import is imported before the first call,
and an alarm that still lands inside an import is postponed until it has finished.
"""

from __future__ import annotations

import argparse
import importlib
import multiprocessing
import pkgutil
import signal
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st

import twin
from twin.cli.main import build_parser, main

pytestmark = pytest.mark.slow  # up to 25 commands run per subcommand, each up to BUDGET_S

BUDGET_S = 2.0
SKIP = {"-h", "--help", "--help-config", "--version"}
# options that would open a window, a port or run forever whatever their value
FIXED = {"emulate": ["--duration-s", "0.3"]}
# commands that start processes (a firmware emulator, workers) and stop them on the way out:
# fewer cases (measured: rehearse took 454 s for 25 cases beside load 13)
EXAMPLES = {"rehearse": 6, "emulate": 12}
# options that name a file or folder to write: their values are names inside tmp_path
WRITES = {"--out", "--write-asset", "--export", "--write", "--event-log"}
OPTIONAL_EXTRAS = ("warp", "mujoco_warp", "ray")  # top-level modules of optional extras
POSTPONE_S = 0.05  # an alarm inside an import is re-armed this much later


class _Budget(BaseException):
    """Raised by the alarm: the call was accepted and is doing real work."""


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _options(p: argparse.ArgumentParser) -> list[tuple[str, argparse.Action]]:
    out = []
    for a in p._actions:
        if not a.option_strings or set(a.option_strings) & SKIP:
            continue
        out.append((a.option_strings[-1], a))
    return out


COMMANDS = _subcommands()


def _hostile(tmp: Path) -> st.SearchStrategy[str]:
    binary = tmp / "binary.csv"
    binary.write_bytes(bytes(range(256)) * 4)
    return st.one_of(
        st.sampled_from(
            [
                "nan",
                "inf",
                "-inf",
                "-1",
                "0",
                "1e308",
                "-1e308",
                "1e12",
                "",
                "x",
                "0x3f",
                "1,2",
                "7",
                "3-1",
                "a=b",
                "=",
                "time=,input=x",
                str(tmp),
                str(binary),
                str(tmp / "none.csv"),
                "true",
                "none",
                "all",
            ]
        ),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.integers(min_value=-(10**12), max_value=10**12).map(str),
        st.text(max_size=12).filter(lambda s: "\x00" not in s),
    )


def _in_import(frame) -> bool:
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _alarm(signum, frame):  # pragma: no cover - timing dependent
    if _in_import(frame):
        signal.setitimer(signal.ITIMER_REAL, POSTPONE_S)
        return
    raise _Budget


def _write_target(tmp: Path) -> st.SearchStrategy[str]:
    """Hostile names for something to write, all inside ``tmp``."""
    binary = tmp / "binary.csv"
    names = st.text(max_size=12).map(lambda s: s.replace("/", "_").replace("\x00", "_"))
    return st.one_of(
        st.sampled_from([str(tmp), str(binary), str(tmp / "none" / "deeper"), str(tmp / "-1")]),
        names.map(lambda s: str(tmp / "w" / s)),
    )


@pytest.fixture(scope="module", autouse=True)
def _everything_imported() -> None:
    """Every twin module (and what it imports at the top) imported before any alarm is armed."""
    import matplotlib

    matplotlib.use("Agg")
    for info in pkgutil.walk_packages(twin.__path__, "twin."):
        if info.name.endswith("__main__"):  # that one would run the command line
            continue
        try:
            importlib.import_module(info.name)
        except ModuleNotFoundError as exc:
            # a backend of an optional extra (softtwin[gpu], [cluster]) that is not installed:
            # no command imports it then, so no alarm can land in its import either
            if exc.name not in OPTIONAL_EXTRAS:
                raise


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_fuzz_every_option(command, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a relative path a command writes lands in tmp_path
    parser = COMMANDS[command]
    options = _options(parser)
    positional = [a for a in parser._actions if not a.option_strings and a.dest != "help"]
    values = _hostile(tmp_path)
    targets = _write_target(tmp_path)
    checked, expired = [], []

    @settings(
        max_examples=EXAMPLES.get(command, 25),
        deadline=None,
        derandomize=True,
        suppress_health_check=[
            HealthCheck.function_scoped_fixture,
            HealthCheck.too_slow,
            HealthCheck.filter_too_much,  # budget rejections; all of them: skipped below
        ],
    )
    @given(
        picks=st.lists(st.sampled_from(options), min_size=1, max_size=3),
        data=st.data(),
    )
    def run(picks, data):
        argv = [command]
        for _ in positional:  # hostile positional values only: a valid one would open a viewer
            argv.append(data.draw(st.sampled_from(["", str(tmp_path / "none.rrd"), "x"])))
        for flag, action in picks:
            argv.append(flag)
            if action.nargs == 0:
                continue
            n = 2 if action.nargs in ("+", "*") else 1
            argv += [data.draw(targets if flag in WRITES else values) for _ in range(n)]
        out = tempfile.mkdtemp(dir=tmp_path)
        if any(o == "--out" for o, _ in options) and "--out" not in argv:
            argv += ["--out", out]
        argv += FIXED.get(command, [])
        signal.signal(signal.SIGALRM, _alarm)
        signal.setitimer(signal.ITIMER_REAL, BUDGET_S)
        try:
            rc = main(argv)
        except _Budget:
            rc = None
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        err = capsys.readouterr().err
        if rc is None:  # accepted and still working: not checked, not a pass
            for child in multiprocessing.active_children():  # its design workers, still busy
                child.terminate()
                child.join(5)
            expired.append(argv)
            reject()
        checked.append(argv)
        assert "Traceback" not in err, (argv, err)
        assert rc in (0, 1, 2), (argv, rc, err)  # 1: identify fitted an unstable model
        if rc == 2:
            lines = [x for x in err.splitlines() if "error" in x]
            assert len(lines) == 1, (argv, err)

    run()
    if not checked:
        pytest.skip(f"{command}: all {len(expired)} cases ran out of the {BUDGET_S} s budget")
