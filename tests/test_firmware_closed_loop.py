"""One short closed loop through the firmware image: ``twin emulate --firmware`` (the built
sketch in simavr, the twin behind its pins) and ``twin simulate --rig PORT --controller smc
--smc robust --on-board`` (the robust SMC designed on the nominal twin, uploaded, run by the AVR
build of controller.c at each fresh orientation sample; the default tracking SMC has no firmware
port yet). Judged against the nominal twin's own open loop
(computed here, not by the rig): the board's SMC must cut the overshoot and halve the residual
vibration, and the board must have stepped once per sample it received."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_rig_support import env

from twin.rig.board.firmware_sim import IMAGE_SENSORS


def _twin(*argv: str, cwd: Path) -> dict:
    proc = subprocess.run([sys.executable, "-m", "twin.cli", *argv], capture_output=True,
                          text=True, cwd=cwd, env=env(), timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.slow
@pytest.mark.skipif(not Path(IMAGE_SENSORS).exists(), reason="firmware not built (build.sh)")
def test_the_board_smc_beats_open_loop_through_the_firmware(tmp_path: Path) -> None:
    twin_open = _twin("simulate", "--json", "--no-rrd", "--out", "open", cwd=tmp_path)["metrics"]
    # the SMC's ARX model, identified on the nominal twin (as twin compare does)
    _twin("simulate", "--controller", "smc", "--smc", "robust", "--json", "--no-rrd", "--out",
          "design", cwd=tmp_path)  # fmt: skip
    model = tmp_path / "design" / "smc_model.json"
    assert model.exists()
    out, err, events = tmp_path / "emu.out", tmp_path / "emu.err", tmp_path / "events.jsonl"
    argv = [sys.executable, "-m", "twin.cli", "emulate", "--firmware", "--event-log", str(events)]
    with out.open("w") as fo, err.open("w") as fe:
        proc = subprocess.Popen(argv, stdout=fo, stderr=fe, text=True, env=env(), cwd=tmp_path)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not out.read_text().startswith("/dev/"):
            assert proc.poll() is None, err.read_text()
            time.sleep(0.05)
        port = out.read_text().split()[0]
        rig = _twin("simulate", "--rig", port, "--controller", "smc", "--smc", "robust",
                    "--on-board", "--model", str(model), "--json", "--no-rrd", "--out", "rig",
                    cwd=tmp_path)  # fmt: skip
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(60)
    m = rig["metrics"]
    o, r = twin_open["overshoot_deg"], twin_open["residual_vibration_deg"]
    print(
        f"board SMC through the firmware: {m['overshoot_deg']:.2f} / "
        f"{m['residual_vibration_deg']:.2f} deg; open loop (twin) {o:.2f} / {r:.2f}"
    )
    assert m["overshoot_deg"] < twin_open["overshoot_deg"]
    assert m["residual_vibration_deg"] <= 0.5 * twin_open["residual_vibration_deg"]
    summary = json.loads(events.read_text().splitlines()[-1])["summary"]
    assert summary["tx_frames_dropped"] == 0 and summary["host_rx_lost"] == 0
    status = json.loads((tmp_path / "rig" / "status.json").read_text())
    assert status["status"] == "completed"
