"""The batched twin against the one-run path: each lane of a ``BatchTwin`` is ``TwinPlant(cfg)``
run alone, each lockstep deactuation is ``run_deactuation`` with a ``TrueAngleRecorder``, and a
chunk of robustness draws gives ``run_draw``'s results, all bit for bit (the same code of the
physics; the comparison is with the independent one-run loop)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from twin.experiments import robustness as rb
from twin.experiments.design import ControllerDesign
from twin.experiments.episode import DeactuationSpec, run_deactuation
from twin.experiments.lockstep import run_deactuations
from twin.physics import gas_native
from twin.physics.batch import BatchTwin
from twin.physics.config import ConfigError, TwinConfig, preset
from twin.physics.twin_plant import TwinPlant
from twin.plant import Command, InitialState

pytestmark = pytest.mark.skipif(gas_native.load() is None, reason="no C compiler")

BT = preset("bluetooth").sensor


def _cfgs() -> list[TwinConfig]:
    base = TwinConfig()
    out = [
        base.with_overrides(
            {
                "body.youngs_modulus_pa": 69e3 * (0.8 + 0.1 * i),
                "pneumatics.valve_delay_s": 0.005 * (1 + 0.3 * i),
                "body.plate_mass_kg": 0.01 * (0.6 + 0.3 * i),
            }
        )
        for i in range(3)
    ]
    out.append(dataclasses.replace(out[1], sensor=BT))  # noise, drops, 15 ms latency
    out.append(out[1])  # the same config twice: one settling, two lanes
    return out


def _row(m) -> list[float]:
    return [m.t_s, m.angle_rad, m.direction_rad, m.fresh, m.sample_age_s, *m.pressure_pa]


def test_each_lane_is_the_twin_run_alone():
    cfgs = _cfgs()
    rng = np.random.default_rng(3)
    n_per = 40
    cmds = []
    for k in range(n_per):
        row = []
        for _ in cfgs:
            if k % 10 < 6:
                sp = rng.uniform(0, 40e3, size=6)
                sp[[1, 2, 4, 5]] = 0.0
                row.append(Command.pressures(sp))
            else:
                row.append(Command.valves(rng.choice([1, 2, 3], size=6)))
        cmds.append(row)
    init = InitialState.chamber_held(0, 35e3, settle_s=0.5)
    bt = BatchTwin(cfgs, nthread=2)
    got = [[_row(m) + list(m.valve_state) for m in bt.reset(init)]]
    for row in cmds:
        bt.write(row)
        got.append([_row(m) + list(m.valve_state) for m in bt.advance()])
    got = np.asarray(got, dtype=float)  # (periods + 1, lanes, values)
    for i, cfg in enumerate(cfgs):
        plant = TwinPlant(cfg)
        ref = [_row(plant.reset(init)) + list(plant.read().valve_state)]
        for row in cmds:
            m = plant.step(row[i])
            ref.append(_row(m) + list(m.valve_state))
        np.testing.assert_array_equal(got[:, i], np.asarray(ref, dtype=float))
    assert np.ptp(got[:, :, 5]) > 20e3  # chamber 0 really moved
    assert not got[:, 3, 3].all()  # the bluetooth lane dropped samples


def _one_run(cfg, ctrl, spec):
    plant = rb.TrueAngleRecorder(TwinPlant(cfg), spec.chamber)
    run = run_deactuation(plant, ctrl, spec)
    return run, np.asarray(plant.true_rad)


def test_lockstep_deactuations_are_the_one_run_deactuations():
    cfgs = _cfgs()[:4]
    design = ControllerDesign(TwinConfig())
    gains = {"k1": 1.0, "k2": 1.5, "gain_pa_per_rad_s": 1200.0}
    kinds = [("open", {}), ("smc", {"m": 1.0, "b": 20.0, "k_bar": 500.0}), ("pid", gains)]
    kinds.append(kinds[1])
    spec = DeactuationSpec(duration_s=0.6, settle_s=0.5)
    lanes = [design.controller(k, p) for k, p in kinds]
    runs = run_deactuations(cfgs, lanes, spec)
    fields = ("t_s", "angle_rad", "direction_rad", "signed_angle_rad", "command_pa")
    fields += ("pressure_pa", "valve_state", "fresh", "sample_age_s")
    for cfg, (kind, params), (run, true) in zip(cfgs, kinds, runs, strict=True):
        ref, ref_true = _one_run(cfg, design.controller(kind, params), spec)
        for f in fields:
            np.testing.assert_array_equal(getattr(run, f), getattr(ref, f), err_msg=f)
        assert run.release_index == ref.release_index and run.events == ref.events
        assert run.controller_signals.keys() == ref.controller_signals.keys()
        for name, sig in ref.controller_signals.items():
            np.testing.assert_array_equal(run.controller_signals[name], sig)
        np.testing.assert_array_equal(true, ref_true)
    assert np.ptp(runs[1][0].command_pa) > 1e3  # the SMC really acted


def test_a_chunk_of_robustness_draws_gives_run_draws_results():
    cfg = TwinConfig().with_overrides({"experiment.duration_s": 1.2, "experiment.settle_s": 0.4})
    design = ControllerDesign(cfg)
    model = design.arx_model()
    gains = {"k1": 1.0, "k2": 1.5, "gain_pa_per_rad_s": 1200.0}
    ctrls = rb.study_controllers(cfg.pneumatics.supply_pressure_pa, gains)
    jobs = [rb.DrawJob(i, 7, "mixed", cfg, ctrls, cfg, model) for i in range(3)]
    batched = rb.run_draw_chunk(jobs)
    for job, got in zip(jobs, batched, strict=True):
        ref = rb.run_draw(job)
        assert got["draw"] == ref["draw"] and got["factors"] == ref["factors"]
        assert got["rows"] == ref["rows"]
        for label, trace in ref["traces"].items():
            np.testing.assert_array_equal(got["traces"][label], trace)
        np.testing.assert_array_equal(got["t_s"], ref["t_s"])
    assert {r["factors"]["bluetooth"] for r in batched} == {0, 1}


def test_twins_of_different_structure_cannot_share_a_batch():
    a = TwinConfig()
    b = a.with_overrides({"sim.physics_dt_s": 5e-4})
    with pytest.raises(ConfigError, match=r"sim.physics_dt_s = 0.0005 in one twin"):
        BatchTwin([a, b])
    with pytest.raises(ConfigError, match="nthread = 0"):
        BatchTwin([a], nthread=0)
    board = a.with_overrides({"pneumatics.actuation": "board"})  # its regulator is not in C
    with pytest.raises(ConfigError, match=r"pneumatics\.actuation = 'board'"):
        BatchTwin([a, board])


def test_the_study_is_the_same_batched_on_two_workers_and_one_run_at_a_time():
    cfg = TwinConfig().with_overrides({"experiment.duration_s": 1.2, "experiment.settle_s": 0.4})
    model = ControllerDesign(cfg).arx_model()
    ctrls = rb.study_controllers(cfg.pneumatics.supply_pressure_pa, None)
    args = (cfg, cfg, ctrls, model, 5, 3, "mixed")
    done = []
    fast = rb.run_study(*args, workers=2, on_done=lambda: done.append(1), batched=True)
    slow = rb.run_study(*args, workers=1, batched=False)
    assert fast["rows"] == slow["rows"] and fast["summary"] == slow["summary"]
    assert fast["draws"] == slow["draws"] and len(done) == 5


def test_open_loop_runs_are_the_twins_run_alone():
    from twin.physics.batch import run_open_loop

    cfgs = _cfgs()[:3]
    cmds = [Command.valves([1, 3, 3, 3, 3, 3])] * 5 + [Command.valves([3] * 6)] * 10
    init = InitialState(settle_s=0.2)
    out = run_open_loop(cfgs, init, cmds, chamber=0)
    for i, cfg in enumerate(cfgs):
        plant = TwinPlant(cfg)
        ms = [plant.reset(init)] + [plant.step(c) for c in cmds]
        np.testing.assert_array_equal(
            out["signed_angle_rad"][i], [m.signed_angle_rad(0) for m in ms]
        )
        np.testing.assert_array_equal(out["pressure_pa"][i], [m.pressure_pa for m in ms])
    assert np.ptp(out["pressure_pa"][:, :, 0]) > 10e3
