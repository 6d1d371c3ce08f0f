"""Without hardware: `twin emulate` in one process, `twin simulate --rig` in another."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from test_rig_support import Emulator

pytestmark = pytest.mark.slow  # twin commands against a virtual rig in another process


@pytest.fixture
def emulator():
    # --regulator twin: this test compares the rig path with the twin run, so the same (twin)
    # regulator holds the chamber; the board's band regulator is checked in test_rig_pty
    with Emulator("--watchdog-ms", "1000", "--regulator", "twin", plant=None) as emu:
        yield emu.path


def _twin(*argv, cwd):
    proc = subprocess.run([sys.executable, "-m", "twin.cli", *argv], capture_output=True,
                          text=True, cwd=cwd, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_simulate_on_the_virtual_rig_matches_the_twin(emulator, tmp_path):
    rig = _twin("simulate", "--rig", emulator, "--live", "--json", "--out", "rig", cwd=tmp_path)
    twin = _twin("simulate", "--json", "--no-rrd", "--out", "twin", cwd=tmp_path)
    assert rig["plant"] == f"rig {emulator}"
    for key in ("release_angle_deg", "swing_deg", "overshoot_deg"):
        assert rig["metrics"][key] == pytest.approx(twin["metrics"][key], abs=1.0), key
    status = json.loads((tmp_path / "rig" / "rig_status.json").read_text())
    assert status["status"] == "completed"
    assert status["summary"]["lost_frames"] == 0
    streamed = (tmp_path / "rig" / "rig_stream.csv").read_text().splitlines()
    written = (tmp_path / "rig" / "timeseries.csv").read_text().splitlines()
    # the stream holds every sample as it was taken (reset included), the run file the run
    assert len(streamed) >= len(written)
    # same columns; the run file adds the controller's internals
    assert written[1].startswith(streamed[1])
    # the live recording received every streamed sample while the run went on
    from tests.test_viz import read, series

    t, _angle = series(
        read(tmp_path / "rig" / "live.rrd")["/plots/angle_deg/rig"], "Scalars:scalars"
    )
    assert len(t) == len(streamed) - 2
    assert (tmp_path / "rig" / "run.rrd").stat().st_size > 0


def test_missing_port_is_one_line(tmp_path):
    argv = ["simulate", "--rig", "/dev/nonexistent0", "--no-rrd", "--out", "x"]
    proc = subprocess.run([sys.executable, "-m", "twin.cli", *argv], capture_output=True,
                          text=True, cwd=tmp_path, timeout=60)  # fmt: skip
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "/dev/nonexistent0" in lines[0], proc.stderr


def test_compare_on_the_virtual_rig_completes_in_one_run_folder(emulator, tmp_path):
    # the rig runs stream into the run folder, which therefore exists before the metrics are
    # written there (it used to be created twice and then refused as not empty)
    short = ["--set", "experiment.settle_s=0.3", "--set", "experiment.duration_s=0.4"]
    res = _twin("compare", "--rig", emulator, *short, "--json", "--no-rrd", "--out", "cmp",
                cwd=tmp_path)  # fmt: skip
    assert res["plant"] == f"rig {emulator}" and res["run_folder"] == "cmp"
    assert len(res["metrics"]) == 6 and "smc_b20" in res["metrics"]
    folder = tmp_path / "cmp"
    assert (folder / "metrics.json").exists() and (folder / "compare.png").exists()
    for label in res["metrics"]:
        status = json.loads((folder / label / "rig_status.json").read_text())
        assert status["status"] == "completed", label
