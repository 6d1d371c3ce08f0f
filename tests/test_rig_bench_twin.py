"""The virtual rig with the MuJoCo twin behind it, and the benchmark harness (short run)."""

from __future__ import annotations

import pytest
from test_rig_support import Emulator

from twin.plant import Command, InitialState
from twin.rig.bench import run_benchmarks
from twin.rig.host.plant import RigPlant

pytestmark = pytest.mark.slow  # the rig benchmark over a pty, the emulator in another process


def test_emulator_with_mujoco_twin() -> None:
    with Emulator("--pressure-sensors", "all", "--angle-limit-deg", "120", plant="twin") as emu:
        plant = RigPlant(emu.path)
        try:
            m0 = plant.reset(InitialState.chamber_held(0, 20e3, settle_s=0.3))
            for _ in range(25):
                plant.write(Command.valves([3] * 6))
                plant.advance()
            m = plant.read()
            assert m.t_s == pytest.approx(0.5, abs=0.03)
            assert m0.angle_rad > 0.05 and m0.pressure_pa[0] > 5e3  # chamber 0 inflated
            assert plant.summary()["lost_frames"] == 0
        finally:
            plant.close()


def test_benchmark_rows_short_run() -> None:
    rows = run_benchmarks(periods=100, plant="test_rig_support:FirstOrderPlant")
    names = {r["name"] for r in rows}
    assert {"ping_rtt_median", "loop_lateness_p99", "lost_frames"} <= names
    assert all(set(r) == {"name", "value", "unit", "note"} for r in rows)
    by = {r["name"]: r["value"] for r in rows}
    assert by["lost_frames"] == 0
