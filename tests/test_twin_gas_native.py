"""The compiled gas loop against the pure-Python reference: the same algorithm, two codes."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from twin.physics import gas_native
from twin.physics.config import TwinConfig
from twin.physics.twin_plant import TwinPlant
from twin.plant import Command, InitialState

pytestmark = pytest.mark.skipif(gas_native.load() is None, reason="no C compiler")


def _run(native: bool, cfg: TwinConfig, settle_s: float = 0.5) -> np.ndarray:
    rng = np.random.default_rng(5)
    plant = TwinPlant(cfg, native=native)
    assert plant.native is native
    m = plant.reset(InitialState.chamber_held(0, 35e3, settle_s=settle_s))
    rows = []
    for k in range(100):
        if k % 25 < 12:  # setpoints every period on two opposite chambers
            a, b = rng.uniform(0.0, 40e3, size=2)
            cmd = Command.pressures([a, 0.0, 0.0, b, 0.0, 0.0])
        else:
            cmd = Command.valves(rng.choice([1, 2, 3], size=6))
        m = plant.step(cmd)
        rows.append([m.angle_rad, m.direction_rad, *m.pressure_pa, *m.valve_state])
    return np.asarray(rows)


@pytest.mark.parametrize("dt, c_wall", [(1e-3, 0.0), (5e-4, 0.0), (1e-3, 3e-11)])
def test_c_and_python_agree_over_a_whole_run(dt, c_wall):
    cfg = TwinConfig().with_overrides(
        {"sim.physics_dt_s": dt, "pneumatics.wall_compliance_m3_pa": c_wall}
    )
    c, py = _run(True, cfg), _run(False, cfg)
    np.testing.assert_array_equal(c[:, 8:], py[:, 8:])  # valve states
    np.testing.assert_allclose(c[:, :8], py[:, :8], rtol=1e-12, atol=1e-9)
    assert np.ptp(c[:, 2]) > 20e3 and np.ptp(c[:, 5]) > 20e3  # both chambers really moved


def test_c_and_python_agree_under_rk4():
    # RK4: the step's mean pressure as the control, mj_step + mj_step1, all damping in the model.
    # RK4 treats damping explicitly: beta omega_max^2 h must stay below ~2.8 (0.2 ms here), and
    # the reset's critically damped settling is out of reach, so the run starts unsettled
    cfg = TwinConfig().with_overrides({"sim.integrator": "RK4", "sim.physics_dt_s": 2e-4})
    c, py = _run(True, cfg, settle_s=0.0), _run(False, cfg, settle_s=0.0)
    np.testing.assert_array_equal(c[:, 8:], py[:, 8:])
    np.testing.assert_allclose(c[:, :8], py[:, :8], rtol=1e-12, atol=1e-9)
    assert np.ptp(c[:, 2]) > 20e3


def test_c_and_python_agree_with_sensor_latency():
    cfg = TwinConfig().with_overrides({"sensor.latency_s": 0.015})
    c, py = _run(True, cfg), _run(False, cfg)
    np.testing.assert_allclose(c[:, :8], py[:, :8], rtol=1e-12, atol=1e-9)


def test_without_a_compiler_the_python_gas_runs_after_one_warning_line(tmp_path):
    env = {**os.environ, "CC": "/bin/false", "XDG_CACHE_HOME": str(tmp_path)}
    code = (
        "from twin.physics.twin_plant import TwinPlant; from twin.plant import InitialState;"
        "p = TwinPlant(); p.reset(InitialState()); print(p.native)"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert res.stdout.strip() == "False"
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "compiled gas model unavailable" in lines[0]


def test_the_library_is_cached_by_source_and_mujoco_version():
    path = gas_native.library_path()
    assert path.exists() and path.name.startswith("gas-")
