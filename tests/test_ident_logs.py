"""Loading run CSVs (the runlog format) for identification, and every bad-input message."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.experiments.runlog import RunRecord
from twin.ident.data import IdentificationError
from twin.ident.logs import from_record, load_log


def record(N=300, dt=0.02, chamber=2, jitter=None, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(N) * dt
    if jitter is not None:
        t = t + jitter * rng.uniform(-1, 1, N)
    p = np.zeros((N, 6))
    p[:, chamber] = 20e3 * (np.arange(N) % 100 < 40)
    valves = np.full((N, 6), 3)
    phase = np.arange(N) % 100
    valves[:, chamber] = np.where(phase < 20, 1, np.where(phase < 40, 2, 3))
    ang = 0.3 * np.sin(np.arange(N) / 10.0)
    return RunRecord(
        dt=dt,
        chamber=chamber,
        t_s=t,
        angle_rad=np.abs(ang),
        direction_rad=np.zeros(N),
        signed_angle_rad=ang,
        reference_rad=np.zeros(N),
        command_pa=np.zeros(N),
        pressure_pa=p,
        valve_state=valves,
        fresh=np.ones(N, dtype=bool),
        sample_age_s=np.zeros(N),
        controller_signals={"smc_s": rng.standard_normal(N)},
    )


def one_line(exc_info) -> str:
    msg = str(exc_info.value)
    assert "\n" not in msg
    return msg


def test_loads_si_and_cycles(tmp_path):
    rec = record()
    path = rec.write_csv(tmp_path / "run.csv")
    d = load_log(path)
    assert d.dt == pytest.approx(0.02)
    np.testing.assert_allclose(d.y, rec.signed_angle_rad, rtol=1e-8, atol=1e-12)  # rad
    np.testing.assert_allclose(d.u, rec.pressure_pa[:, 2], rtol=1e-8, atol=1e-9)  # Pa
    assert d.source["input_column"] == "p2_kpa"  # chamber from the header comment
    assert d.cycle_starts.tolist() == [0, 100, 200]
    d2 = load_log(path, output_column="angle_deg", input_column="p0_kpa", chamber=0)
    np.testing.assert_allclose(d2.y, rec.angle_rad, rtol=1e-8, atol=1e-12)
    np.testing.assert_array_equal(d2.u, 0.0)
    d3 = from_record(rec)
    np.testing.assert_array_equal(d3.y, rec.signed_angle_rad)
    assert d3.cycle_starts.tolist() == [0, 100, 200]


def test_missing_file(tmp_path):
    with pytest.raises(IdentificationError, match=r"log file '.*nope\.csv' does not exist") as e:
        load_log(tmp_path / "nope.csv")
    one_line(e)


def test_missing_columns_named_and_listed(tmp_path):
    path = record().write_csv(tmp_path / "run.csv")
    with pytest.raises(IdentificationError, match=r"column\(s\) p9_kpa, foo_deg not in") as e:
        load_log(path, output_column="foo_deg", input_column="p9_kpa")
    msg = one_line(e)
    assert "columns there: time_s, angle_deg" in msg and "smc_s" in msg


def test_nan_reported_with_column_count_and_first_row(tmp_path):
    rec = record()
    rec.signed_angle_rad[[17, 40, 41]] = math.nan
    path = rec.write_csv(tmp_path / "run.csv")
    with pytest.raises(
        IdentificationError,
        match=r"column signed_angle_deg in run\.csv has 3 NaN values \(first at sample 17, file"
        r" line 20\)",
    ) as e:
        load_log(path)
    one_line(e)
    with open(path) as fh:
        assert fh.read().splitlines()[19].startswith("0.34")  # line 20 is sample 17 (t = 0.34 s)


def test_non_uniform_sampling_reports_jitter_and_resamples(tmp_path):
    rec = record(jitter=0.004)
    path = rec.write_csv(tmp_path / "run.csv")
    dts = np.diff(rec.t_s)
    max_jit = np.max(np.abs(dts - 0.02))
    with pytest.raises(
        IdentificationError,
        match=rf"non-uniform sampling .* Ts = 0\.02 s, max \|diff\(t\) - Ts\| = {max_jit:.3g} s,"
        rf" std {np.std(dts - 0.02):.3g} s; pass resample=True",
    ) as e:
        load_log(path)
    one_line(e)
    d = load_log(path, resample=True)
    np.testing.assert_allclose(np.diff(d.t), 0.02, atol=1e-12)
    t_ref = d.t
    np.testing.assert_allclose(d.y, np.interp(t_ref, rec.t_s, rec.signed_angle_rad), atol=1e-8)
    assert d.source["resampled"]["from_samples"] == 300


def test_too_few_samples_for_order(tmp_path):
    path = record(N=12).write_csv(tmp_path / "run.csv")
    with pytest.raises(
        IdentificationError,
        match=r"12 samples, too few for orders \(n=6, m=6, delay=2\); need at least 21$",
    ) as e:
        load_log(path, orders=(6, 6, 2))
    one_line(e)


def test_time_must_increase(tmp_path):
    rec = record()
    rec.t_s[50] = rec.t_s[49]
    path = rec.write_csv(tmp_path / "run.csv")
    with pytest.raises(IdentificationError, match="does not increase at sample 50"):
        load_log(path)


def test_malformed_row(tmp_path):
    path = record().write_csv(tmp_path / "run.csv")
    lines = path.read_text().splitlines()
    lines[5] = lines[5] + ",1"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(IdentificationError, match=r"run\.csv line 6: 22 fields, header has 21"):
        load_log(path)


def test_log_limit_is_the_config_run_limit() -> None:
    from twin.ident.logs import MAX_LOG_SAMPLES
    from twin.physics.config import MAX_SAMPLES

    assert MAX_LOG_SAMPLES == MAX_SAMPLES
