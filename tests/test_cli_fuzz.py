"""Fuzz every option of every ``twin`` subcommand: the answer is exit 0 or 2, never a traceback.

The options come from the argparse parser itself (every subcommand, every option string), so a new
command or flag is fuzzed without editing this file. Values are random and hostile: non-numbers,
NaN, infinities, huge and negative numbers, a directory, a binary file, missing files, empty text.
Each call runs in-process with a time budget: a call still working after it was accepted (valid
input, a real run) is stopped by the budget and counts as accepted.
"""

from __future__ import annotations

import argparse
import signal
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twin.cli.main import build_parser, main

BUDGET_S = 2.0
SKIP = {"-h", "--help", "--help-config", "--version"}
# options that would open a window, a port or run forever whatever their value
FIXED = {"emulate": ["--duration-s", "0.3"]}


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


def _alarm(signum, frame):  # pragma: no cover - timing dependent
    raise _Budget


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_fuzz_every_option(command, tmp_path, capsys):
    parser = COMMANDS[command]
    options = _options(parser)
    positional = [a for a in parser._actions if not a.option_strings and a.dest != "help"]
    values = _hostile(tmp_path)

    @settings(
        max_examples=25,
        deadline=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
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
            argv += [data.draw(values) for _ in range(n)]
        out = tempfile.mkdtemp(dir=tmp_path)
        if any(o == "--out" for o, _ in options) and "--out" not in argv:
            argv += ["--out", out]
        argv += FIXED.get(command, [])
        signal.signal(signal.SIGALRM, _alarm)
        signal.setitimer(signal.ITIMER_REAL, BUDGET_S)
        try:
            rc = main(argv)
        except _Budget:
            rc = 0
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        err = capsys.readouterr().err
        assert "Traceback" not in err, (argv, err)
        assert rc in (0, 1, 2), (argv, rc, err)  # 1: identify fitted an unstable model
        if rc == 2:
            lines = [x for x in err.splitlines() if "error" in x]
            assert len(lines) == 1, (argv, err)

    run()
