"""``twin rehearse --on-board`` runs the controller on the board (from 09:24 to 11:25 it ran
them on the host: ``run_all(..., on_board=False)``, and nothing noticed): the board reports its
steps for the SMC row and none for the open loop (the host's), the by-step references reach it
in time, and the default SMC on the board beats the firmware's own open loop (the bar is the
open-loop row of the same run, not the twin's)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from test_rig_support import env

from twin.rig.board.firmware_sim import IMAGE_SENSORS


@pytest.mark.slow  # the firmware in simavr, paced to the wall clock, plus the design: ~1 min
@pytest.mark.skipif(not Path(IMAGE_SENSORS).exists(), reason="firmware not built (build.sh)")
def test_rehearse_on_board_runs_on_the_board_and_beats_open_loop(tmp_path: Path) -> None:
    argv = [sys.executable, "-m", "twin.cli", "rehearse", "--on-board", "--only", "smc_b25",
            "--firmware", str(IMAGE_SENSORS), "--json", "--no-rrd", "--out", "r"]  # fmt: skip
    proc = subprocess.run(argv, capture_output=True, text=True, cwd=tmp_path, env=env(),
                          timeout=900)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info["on_board"] is True and info["pace"] == "board"
    board = info["board"]
    assert board["open"] is None  # open loop: the host's valve commands
    b25 = board["smc_b25"]
    assert b25 is not None and b25["ref_step"] is True  # the board ran it, by-step references
    assert b25["steps"] >= 90  # ~100 periods: paced by the board, none lost to a slow machine
    assert b25["late_refs"] <= 3  # a step on an older step's values: at most the first few
    fw = info["firmware"]
    opn, smc = fw["open"], fw["smc_b25"]
    assert smc["overshoot_deg"] < opn["overshoot_deg"]
    assert smc["residual_vibration_deg"] <= 0.5 * opn["residual_vibration_deg"]
