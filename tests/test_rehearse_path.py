"""``twin rehearse``'s command path: the delay the board-actuated twin gives a command
(``pneumatics.board_command_delay_s``) from the frames at 115200 baud, the host's tick and the
board's loop measured in simavr; and the path measured in a rehearsal (the emulator's event log:
board times of each orientation sample, of the board's bytes out and of the host's bytes in)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from twin.cli.rehearse import command_path_s, host_path_ms


def test_the_host_path_is_its_frames_its_tick_and_the_boards_loop() -> None:
    frames = (52 + 20) * 10 / 115200  # TELEMETRY + SET_PRESSURES, 10 bits a byte [s]
    board = 0.0020 + 0.0014  # simavr: line -> TELEMETRY out, command frame -> setpoint [s]
    steps = 2 * 0.00025  # the emulator's 0.5 ms step, once each way, on average [s]
    for phase in (0.2, 0.5, 0.8):
        want = frames + board + steps + phase * 0.02
        assert command_path_s(False, phase, 0.02) == pytest.approx(want, abs=1e-12)
    assert command_path_s(True, 0.5, 0.02) == pytest.approx(0.0025, abs=1e-12)  # its own step


def test_the_measured_path_pairs_each_command_with_the_sample_it_answers(tmp_path: Path) -> None:
    # by hand: a sample every 20 ms; its TELEMETRY out 7.5-12.5 ms later (step-end stamps every
    # 0.5 ms); the host's SET_PRESSURES in at 22.5 + j % 3 ms (a CTRL_REF-sized 16-byte frame and
    # an 8-byte PING between them must not count)
    ev: list[dict] = []
    want = []
    for k in range(30):
        t0 = k * 20_000
        ev.append({"sample": 40.0, "us": t0})
        ev += [{"host_tx": 5, "us": t0 + 7_500 + 500 * i} for i in range(11)]
        ev.append({"host_rx": 8, "us": t0 + 14_000})
        delay = 22_500 + 1000 * (k % 3)
        ev.append({"host_rx": 20, "us": t0 + delay})
        want.append(delay / 1e3)
    ev.sort(key=lambda e: e["us"])
    log = tmp_path / "emulator.jsonl"
    log.write_text("\n".join(json.dumps(e) for e in ev) + "\n")
    got = host_path_ms(log)
    assert got is not None and got["n"] == 30
    assert got["median"] == pytest.approx(23.5, abs=1e-9)
    assert got["p10"] == pytest.approx(22.5, abs=1e-9) and got["p90"] == pytest.approx(
        24.5, abs=1e-9
    )
    assert host_path_ms(tmp_path / "missing.jsonl") is None
