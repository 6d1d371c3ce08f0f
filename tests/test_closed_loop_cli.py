"""``twin compare`` end to end, ZN tuning on the twin, and a NaN fed to a controller."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from controllers.base import ControllerError
from twin.experiments.design import ControllerDesign
from twin.experiments.episode import DeactuationSpec, run_deactuation
from twin.physics.config import ConfigError, TwinConfig
from twin.physics.twin_plant import TwinPlant
from twin.plant import Measurement, ValveState


def test_compare_cli_writes_the_table_folder_and_figure(tmp_path):
    out = tmp_path / "cmp"
    proc = subprocess.run(
        [sys.executable, "-m", "twin.cli", "compare", "--no-rrd", "--json", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert set(info["metrics"]) == {
        "open",
        "smc_b20",
        "smc_b25",
        "pid_k1_1_k2_1.5",
        "pid_k1_1.5_k2_0.5",
        "pid_zn",
    }
    assert (out / "compare.png").stat().st_size > 10_000
    assert (out / "metrics.json").exists() and (out / "config.toml").exists()
    assert (out / "smc_b20.csv").exists() and not (out / "run.rrd").exists()
    assert "done: pid_zn" in proc.stderr


def test_perturbation_parser_keeps_the_old_short_names():
    from twin.experiments.jobs import parse_perturbation, perturbed

    (p,) = parse_perturbation("youngs_modulus=-20%")
    assert (p.key, p.relative) == ("body.youngs_modulus_pa", True)
    assert p.value == pytest.approx(-0.2, rel=1e-12)
    cfg = perturbed(TwinConfig(), [parse_perturbation("plate_mass=+50%")])
    assert cfg.body.plate_mass_kg == pytest.approx(1.5 * TwinConfig().body.plate_mass_kg)
    with pytest.raises(ConfigError, match="stiffness"):
        parse_perturbation("stiffness=-20%")


def test_ziegler_nichols_on_twin_gives_a_usable_pid():
    cfg = TwinConfig()
    design = ControllerDesign(cfg)
    ult, zn = design.ziegler_nichols()
    assert 0.05 < ult.tu_s < 1.0 and ult.ku > 0
    # the ZN "some overshoot" rule (tuning.ZN_RULE): Kp = 0.33 Ku, Ti = Tu / 2, Td = Tu / 3
    assert (zn.kp, zn.ti_s, zn.td_s) == pytest.approx((0.33 * ult.ku, ult.tu_s / 2, ult.tu_s / 3))
    ctrl = design.controller("pid", {})  # gains from ZN
    ctrl.reset(0.1)
    assert math.isfinite(ctrl.step(0.1, 0.0))


class _NanSensor(TwinPlant):
    """The twin with a sensor that returns NaN after the release."""

    def read(self) -> Measurement:
        m = super().read()
        if self._k > 6:
            return Measurement(m.t_s, math.nan, m.direction_rad, m.pressure_pa, m.valve_state)
        return m


def test_a_nan_angle_stops_the_run_with_a_clear_error_and_vents():
    cfg = TwinConfig()
    plant = _NanSensor(cfg)
    gains = {"k1": 1.0, "k2": 1.5, "gain_pa_per_rad_s": 1200.0}
    pid = ControllerDesign(cfg).controller("pid", gains)
    with pytest.raises(ControllerError, match="theta"):
        run_deactuation(plant, pid, DeactuationSpec(duration_s=0.5))
    assert np.all(plant.pneumatics._requested == np.full(6, int(ValveState.EXHAUST)))
