"""The MuJoCo twin through the plant interface: directions, sensor, steps, energy, calibration."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from controllers.open_loop import OpenLoop, OpenLoopParams
from twin.experiments.episode import DeactuationSpec, run_deactuation
from twin.experiments.metrics import deactuation_metrics
from twin.physics.config import BodyConfig, ConfigError, SensorConfig, SimConfig, TwinConfig
from twin.physics.sensor import tilt_from_quat
from twin.physics.twin_plant import TwinPlant
from twin.plant import Command, InitialState, Plant, PlantError, ValveState


def _quat_axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate(([math.cos(angle / 2)], math.sin(angle / 2) * axis))


@pytest.mark.parametrize("azimuth_deg", [0, 60, 135, -90, 180])
def test_tilt_from_quaternion(azimuth_deg):
    # tilting the z axis toward azimuth a = rotating about the horizontal axis a + 90 deg
    a = math.radians(azimuth_deg)
    q = _quat_axis_angle([-math.sin(a), math.cos(a), 0.0], math.radians(25))
    angle, direction = tilt_from_quat(q)
    assert angle == pytest.approx(math.radians(25), abs=1e-12)
    assert math.cos(direction - a) == pytest.approx(1.0, abs=1e-12)


def test_twin_implements_the_plant_interface():
    assert isinstance(TwinPlant(), Plant)


@pytest.mark.parametrize("chamber", range(6))
def test_inflating_a_chamber_bends_the_top_away_from_it(chamber):
    plant = TwinPlant()
    m = plant.reset(InitialState.chamber_held(chamber, 20e3, settle_s=1.0))
    away = math.radians(60 * chamber + 180)
    assert math.cos(m.direction_rad - away) == pytest.approx(1.0, abs=1e-6)
    # a hinge pair is a Cardan joint: an oblique bend leaves the plane by < 0.05 deg at 20 kPa
    # (the same 1e-6 as the direction check above allows)
    assert m.signed_angle_rad(chamber) == pytest.approx(m.angle_rad, rel=1e-6)
    assert m.signed_angle_rad((chamber + 3) % 6) == pytest.approx(-m.angle_rad, rel=1e-6)
    assert m.pressure_pa[chamber] == pytest.approx(20e3, rel=1e-9)
    assert m.valve_state[chamber] == ValveState.HOLD


def test_measurements_are_stamped_on_the_control_period():
    plant = TwinPlant()
    plant.reset(InitialState())
    times = [plant.step(Command.exhaust_all()).t_s for _ in range(5)]
    np.testing.assert_allclose(times, 0.02 * np.arange(1, 6), rtol=0, atol=1e-12)
    assert plant.data.time == pytest.approx(0.1, abs=1e-9)


def test_pressure_mode_holds_the_chamber_and_the_bend():
    plant = TwinPlant()
    plant.reset(InitialState())
    band = plant.cfg.pneumatics.regulator_band_pa
    for _ in range(75):
        m = plant.step(Command.pressures([20e3, 0, 0, 0, 0, 0]))
    assert abs(m.pressure_pa[0] - 20e3) <= band
    # at rest the bend is the static bend at the pressure the chamber holds (0.3% is the
    # angle's share of one band's pressure error plus the residual motion)
    ref = TwinPlant().reset(InitialState.chamber_held(0, float(m.pressure_pa[0])))
    assert m.angle_rad == pytest.approx(ref.angle_rad, rel=3e-3)


def test_sensor_latency_noise_and_drops():
    cfg = TwinConfig(sensor=SensorConfig(latency_s=0.01, drop_probability=0.3, seed=3))
    spec = DeactuationSpec(duration_s=0.6)
    run = run_deactuation(TwinPlant(cfg), OpenLoop(OpenLoopParams(dt=0.02)), spec)
    # the same run sampled every 10 ms without latency: its odd samples are what a 10 ms late
    # sensor sees at the 20 ms samples
    fine = TwinConfig(sim=SimConfig(control_period_s=0.01))
    exact = run_deactuation(TwinPlant(fine), OpenLoop(OpenLoopParams(dt=0.01)), spec)
    fresh = run.fresh
    assert 0.15 < 1 - fresh.mean() < 0.45  # about 30% dropped
    k = np.flatnonzero(fresh[1:]) + 1
    np.testing.assert_allclose(run.sample_age_s[k], 0.01, rtol=0, atol=1e-9)
    np.testing.assert_allclose(
        run.signed_angle_rad[k], exact.signed_angle_rad[2 * k - 1], rtol=0, atol=1e-9
    )
    # held samples repeat the previous value, and their age grows
    held = np.flatnonzero(~fresh)
    held = held[held > 0]
    assert held.size > 0
    np.testing.assert_array_equal(run.angle_rad[held], run.angle_rad[held - 1])
    assert np.all(run.sample_age_s[held] > 0.01)


def test_timestep_convergence_within_one_degree():
    spec = DeactuationSpec(duration_s=1.5)
    runs = {}
    for dt in (0.001, 0.0001):
        plant = TwinPlant(TwinConfig(sim=SimConfig(physics_dt_s=dt)))
        runs[dt] = run_deactuation(plant, OpenLoop(OpenLoopParams(dt=0.02)), spec).signed_angle_rad
    assert np.degrees(np.abs(runs[0.001] - runs[0.0001])).max() < 1.0


def test_undamped_chain_does_not_gain_energy_after_release():
    # at 0.2 ms: the semi-implicit step's bounded energy error (order omega h) stays below 1%
    # (at 1 ms it reaches about 4% with the higher modes the release excites)
    cfg = TwinConfig(body=BodyConfig(damping_beta_s=0.0), sim=SimConfig(physics_dt_s=2e-4))
    rest = TwinPlant(cfg)
    rest.reset(InitialState())  # the vented static equilibrium: the energy datum
    e_rest = rest.kinetic_plus_potential_j()
    plant = TwinPlant(cfg)
    plant.reset(InitialState.chamber_held(0, 35e3))
    energies = []
    for k in range(100):
        plant.step(Command.exhaust_all())
        if k >= 5:  # chamber vented: no external work from here on
            energies.append(plant.kinetic_plus_potential_j() - e_rest)
    e = np.asarray(energies)
    assert e[0] > 1e-4  # joules above the rest state: the chain really swings
    assert e.max() <= 1.01 * e[0], (e[0], e.max())


def test_paper_preset_reproduces_figure_1():
    plant = TwinPlant()
    run = run_deactuation(plant, OpenLoop(OpenLoopParams(dt=0.02)), DeactuationSpec())
    m = deactuation_metrics(run.t_s, run.signed_angle_rad, run.release_index)
    assert m["swing_deg"] == pytest.approx(50.0, rel=0.10)
    assert m["settling_time_s"] == pytest.approx(0.8, rel=0.15)
    assert m["overshoot_deg"] > 5.0  # it really overshoots and rings


def test_run_with_sensor_noise_is_finite_and_ends_vented():
    cfg = replace(TwinConfig(), sensor=SensorConfig(noise_std_rad=0.003, seed=1))
    run = run_deactuation(TwinPlant(cfg), OpenLoop(OpenLoopParams(dt=0.02)), DeactuationSpec())
    assert np.all(np.isfinite(run.signed_angle_rad))
    np.testing.assert_allclose(run.pressure_pa[-10:], 0.0, atol=50.0)


def test_a_diverging_chain_raises_a_plant_error_naming_the_step(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to ./MUJOCO_LOG.TXT
    # the config refuses this step (test_twin_body); the plant's own guard is the last line of
    # defence, for a model whose step was changed behind the config's back
    cfg = TwinConfig().with_overrides({"body.n_segments": 16, "body.damping_beta_s": 0.0,
                                       "sim.physics_dt_s": 0.0005})  # fmt: skip
    plant = TwinPlant(cfg)
    plant.model.opt.timestep = 0.005
    with pytest.raises(PlantError, match=r"physics_dt_s = 0\.005 s is likely too large"):
        plant.reset(InitialState.chamber_held(0, 35e3, settle_s=0.0))
        for _ in range(50):
            plant.step(Command.exhaust_all())


def test_removed_step_keys_are_refused_in_one_line():
    for key in ("pneumatics.coupling_step_s", "pneumatic_step_s"):
        with pytest.raises(ConfigError, match="was removed") as exc:
            TwinConfig().with_overrides({key: 0.001})
        assert "\n" not in str(exc.value)
