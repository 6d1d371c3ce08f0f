"""Calibration replays the valve states when the board applied them (issue 24, item 4).

A loaded host sends its commands late within their periods; a board applies each one when it
arrives and (protocol v3) reports that instant on its own clock. The replay must put each
switch there, inside the period: ``TwinPlant.write_at`` delays a switch by ``offset`` as a valve
delay ``offset`` longer would (checked against that twin, an independent path through the
config), and a log of late commands calibrates to the generating parameters only when its
recorded times are used. A log that cannot say when its commands acted is refused in one line.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.calibration import CalibrationError, calibrate, load_log
from twin.calibration.replay import replay_inputs, valve_events
from twin.calibration.synthetic import cycle_record, write_cycle_log
from twin.cli.main import main
from twin.physics.config import TwinConfig
from twin.physics.twin_plant import TwinPlant
from twin.plant import Command, InitialState

INFLATE = Command.valves([1, 3, 3, 3, 3, 3])


KINDS = {"plugin": {}, "ctypes": {"plugin": False}, "python": {"native": False}}


def _trace(cfg: TwinConfig, offset: float | None, kind: str, n: int = 40) -> np.ndarray:
    plant = TwinPlant(cfg, **KINDS[kind])
    plant.reset(InitialState(settle_s=0.1))
    out = []
    for k in range(n):
        if k == 3 and offset is not None:
            plant.write_at(INFLATE, offset)
        elif k == 3:
            plant.write(INFLATE)
        plant.advance()
        m = plant.read()
        out.append([m.angle_rad, *m.pressure_pa[:2]])
    plant.close()
    return np.array(out)


@pytest.mark.parametrize("kind", list(KINDS))
def test_write_at_is_a_switch_that_much_later(kind):
    dt = 0.005
    base = TwinConfig().with_overrides({"sim.control_period_s": dt})
    offset = 0.0032  # not a whole physics step: the gas splits the step at the switch
    later = base.with_overrides(
        {"pneumatics.valve_delay_s": base.pneumatics.valve_delay_s + offset}
    )
    got, want = _trace(base, offset, kind), _trace(later, None, kind)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    on_time = _trace(base, None, kind)
    assert np.max(np.abs(on_time - got)) > 1e3 * 1e-9  # it did move the switch
    with pytest.raises(ValueError, match=r"offset_s = 0\.005 s; allowed: 0 to the control"):
        TwinPlant(base, **KINDS[kind]).write_at(INFLATE, dt)


TRUE = TwinConfig().with_overrides({"sensor.noise_std_rad": math.radians(0.2), "sensor.seed": 3})
KEYS = "body.youngs_modulus_pa,body.damping_beta_s,pneumatics.valve_delay_s"
START = TRUE.with_overrides({"body.youngs_modulus_pa": 58650.0, "body.damping_beta_s": 0.0308})


def _late(n: int, seed: int = 1) -> np.ndarray:
    """A loaded host's lateness: mean 8 ms, a tail to the end of the period."""
    return np.clip(np.random.default_rng(seed).gamma(2.0, 4e-3, n), 0.0, 0.0199)


@pytest.fixture(scope="module")
def late_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("late") / "late.csv"
    return write_cycle_log(TRUE, 4, path, late_s=_late(400))


@pytest.mark.slow  # a calibration fit (22 s beside load 13)
def test_late_commands_calibrate_to_the_truth_with_the_board_times(late_log):
    log = load_log(late_log)
    t_ev, _ = valve_events(log)
    k = np.flatnonzero(np.any(log.valves[1:] != log.valves[:-1], axis=1)) + 1
    np.testing.assert_allclose(t_ev[1:], (k - 1) * 0.02 + _late(400)[k - 1], atol=1e-9)
    res = calibrate(log, START, KEYS, n_starts=1)
    for key, p in res.parameters().items():
        section, name = key.split(".")
        true = getattr(getattr(TRUE, section), name)
        assert p["determined"] and abs(p["value"] - true) < 3 * p["std"], (key, p, true)
    # assuming the period starts instead leaves a timing error the fit cannot represent
    assumed = calibrate(log, START, KEYS, timing="period-start", n_starts=1)
    assert res.fit_free_run_val_pct > assumed.fit_free_run_val_pct + 2.0
    assert res.fit_free_run_val_pct > 98.0


def _rows(path) -> tuple[str, list[str], list[list[str]]]:
    lines = path.read_text().splitlines()
    return lines[0], lines[1].split(","), [ln.split(",") for ln in lines[2:]]


def _write(path, head, cols, rows) -> str:
    path.write_text("\n".join([head, ",".join(cols), *(",".join(r) for r in rows)]) + "\n")
    return str(path)


def test_a_board_log_without_apply_times_is_refused_in_one_line(late_log, tmp_path, capsys):
    head, cols, rows = _rows(late_log)
    drop = {cols.index("valves_since_s"), cols.index("valve_changes")}
    it = cols.index("time_s")
    for k, r in enumerate(rows):
        r[it] = f"{k * 0.02 + 3e-6 * (k % 3):.9g}"  # a board's clock: microseconds of jitter
    keep = [i for i in range(len(cols)) if i not in drop]
    path = _write(
        tmp_path / "v2.csv", head, [cols[i] for i in keep], [[r[i] for i in keep] for r in rows]
    )
    with pytest.raises(CalibrationError, match=r"cannot be recovered"):
        replay_inputs(load_log(path), "valves")
    replay_inputs(load_log(path), "pressures")  # measured pressures need no command timing
    assert replay_inputs(load_log(path), "valves", "period-start").events_t is not None
    rc = main(["calibrate", "--data", path, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "valves_since_s" in err and "--command-timing period-start" in err, err
    assert not (tmp_path / "out").exists()


def test_states_the_log_never_showed_are_refused(late_log, tmp_path):
    head, cols, rows = _rows(late_log)
    ic = cols.index("valve_changes")
    for r in rows[150:]:  # from line 153 (row 150) on, the count jumped by 2: a state lost
        r[ic] = str(int(float(r[ic])) + 2)
    path = _write(tmp_path / "lost.csv", head, cols, rows)
    with pytest.raises(CalibrationError, match=r"line 153, column valve_changes: .* 2 times"):
        replay_inputs(load_log(path), "valves")
    head, cols, rows = _rows(late_log)
    log = load_log(late_log)
    k = int(np.flatnonzero(np.any(log.valves[1:] != log.valves[:-1], axis=1))[1]) + 1
    rows[k][cols.index("valves_since_s")] = "nan"
    path = _write(tmp_path / "nan.csv", head, cols, rows)
    with pytest.raises(CalibrationError, match=rf"line {k + 3}, column valves_since_s: no apply"):
        replay_inputs(load_log(path), "valves")


def test_the_boards_sample_age_places_each_angle(tmp_path):
    """Telemetry carries the newest sample and its age: the angle was measured age earlier.
    The varying part goes on the clock, the median stays in the fitted latency."""
    rec = cycle_record(TRUE, 2)
    assert len(rec) == 201  # 101 even rows: the median age is theirs, 4 ms
    odd = np.arange(len(rec)) % 2 == 1
    rec.sample_age_s = np.where(odd, 0.016, 0.004)
    log = load_log(rec.write_csv(tmp_path / "age.csv"))
    np.testing.assert_allclose(log.angle_t - log.t, np.where(odd, -0.012, 0.0), atol=1e-12)


def test_the_latency_is_split_at_the_boards_sample_age(tmp_path):
    """A rig's board knows how long it held the sample (its age); the sensor's own delay and
    the link's came before it. A robot whose sensor lags 15 ms, read by a board that held each
    sample 8 ms, shows 23 ms in all: the fit finds the 23 ms, the report splits off the 8."""
    lagging = TRUE.with_overrides({"sensor.latency_s": 0.023})
    rec = cycle_record(lagging, 2)
    rec.sample_age_s = np.full(len(rec), 0.008)  # what the board reported, not the twin's 23 ms
    log = load_log(rec.write_csv(tmp_path / "held.csv"))
    assert log.age_median_s == pytest.approx(0.008, abs=1e-12)
    res = calibrate(log, TRUE, "sensor.latency_s", n_starts=1)
    parts = res.to_json()["latency"]
    assert parts["latency_s"] == pytest.approx(0.023, abs=5e-4)
    assert parts["before_age_s"] == pytest.approx(0.015, abs=5e-4)
    assert parts["sample_age_median_s"] == pytest.approx(0.008, abs=1e-12)
