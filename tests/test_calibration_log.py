"""Calibration log reading: a twin-made log loads; bad logs give one-line errors naming the
column and the line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.calibration import CalibrationError, from_record, load_log
from twin.calibration.replay import replay_inputs
from twin.calibration.synthetic import cycle_record
from twin.ident.data import IdentificationError
from twin.ident.logs import load_log as ident_load_log
from twin.physics.config import TwinConfig

SHORT = {"inflate_s": 0.1, "hold_s": 0.1, "exhaust_s": 0.2}  # 20 periods per cycle


@pytest.fixture(scope="module")
def good_csv(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("log") / "run.csv"
    cycle_record(TwinConfig(), 3, **SHORT).write_csv(path)
    return str(path)


def _lines(path: str) -> list[str]:
    """The file's lines; lines[i] is file line i + 1."""
    with open(path) as fh:
        return fh.read().splitlines()


def _write(tmp_path, lines: list[str]) -> str:
    p = tmp_path / "bad.csv"
    p.write_text("\n".join(lines) + "\n")
    return str(p)


def test_good_log_loads_in_si(good_csv):
    log = load_log(good_csv)
    assert log.dt == pytest.approx(0.02, rel=1e-12)
    assert len(log) == 3 * 20 + 1
    assert log.cycle_starts.tolist() == [1, 21, 41]  # valve state applied from sample 1 on
    assert log.driven_chambers() == [0]
    # CSV holds degrees and kPa; the log holds radians and pascals
    cols = _lines(good_csv)[1].split(",")
    row = _lines(good_csv)[12].split(",")
    k = 10
    assert log.angle_rad[k] == pytest.approx(
        math.radians(float(row[cols.index("signed_angle_deg")]))
    )
    assert log.pressure_pa[k, 0] == pytest.approx(1e3 * float(row[cols.index("p0_kpa")]))
    # replay: the command of period k is the valve state the log shows at sample k + 1
    inputs = replay_inputs(log, "valves")
    np.testing.assert_array_equal(inputs.commands, log.valves[1:])
    assert log.split_index(0.7) == 41  # 2 of 3 cycles fit, the third validates


def test_missing_column(good_csv, tmp_path):
    lines = _lines(good_csv)
    cols = lines[1].split(",")
    j = cols.index("signed_angle_deg")
    j2 = cols.index("angle_deg")
    drop = [c for i, c in enumerate(cols) if i not in (j, j2)]
    out = [lines[0], ",".join(drop)]
    for ln in lines[2:]:
        cells = ln.split(",")
        out.append(",".join(c for i, c in enumerate(cells) if i not in (j, j2)))
    with pytest.raises(CalibrationError, match=r"bad\.csv: column signed_angle_deg missing"):
        load_log(_write(tmp_path, out))


def test_wrong_period_in_header(good_csv, tmp_path):
    lines = _lines(good_csv)
    lines[0] = lines[0].replace("control period 0.02 s", "control period 0.01 s")
    with pytest.raises(CalibrationError, match=r"control period 0\.01 s in the header.* 0\.02 s"):
        load_log(_write(tmp_path, lines))


def test_sample_times_are_kept_and_bad_times_name_the_line(good_csv, tmp_path):
    lines = _lines(good_csv)
    cells = lines[7].split(",")  # sample 5
    cells[0] = str(float(cells[0]) + 0.005)  # a rig board's jitter: kept, the replay uses it
    lines[7] = ",".join(cells)
    log = load_log(_write(tmp_path, lines))
    assert log.t[5] == pytest.approx(0.105, abs=1e-9)
    # one jitter rule with identification: 5 ms off a 20 ms grid is more than its 1 % of Ts
    assert log.jittered and log.max_jitter_s == pytest.approx(0.005, abs=1e-9)
    with pytest.raises(IdentificationError, match=r"non-uniform sampling.*--resample"):
        ident_load_log(_write(tmp_path, lines))
    assert replay_inputs(log, "pressures").times[5] == pytest.approx(0.105, abs=1e-9)
    # a board's clock without the board's apply times: the valve timing is unknown
    with pytest.raises(CalibrationError, match=r"bad\.csv: its clock is a board's .* 5 ms"):
        replay_inputs(log, "valves")
    assert replay_inputs(log, "valves", "period-start").times[5] == pytest.approx(0.105)
    cells[0] = str(float(cells[0]) - 0.03)  # before sample 4
    lines[7] = ",".join(cells)
    with pytest.raises(CalibrationError, match=r"bad\.csv line 8, column time_s: time not incr"):
        load_log(_write(tmp_path, lines))
    cells[0] = str(float(cells[0]) + 0.03)
    lines[7] = ",".join(cells)
    for i in range(7, len(lines)):  # a 3 s pause before sample 5
        c = lines[i].split(",")
        lines[i] = ",".join([str(float(c[0]) + 3.0), *c[1:]])
    with pytest.raises(CalibrationError, match=r"line 8, column time_s: no sample for 3"):
        load_log(_write(tmp_path, lines))


@pytest.mark.parametrize(
    ("line", "column", "value", "match"),
    [
        (10, "p0_kpa", "abc", r"bad\.csv line 10, column p0_kpa: 'abc'"),
        (6, "valve3", "4", r"line 6, column valve3: 4; allowed: 1 inflate"),
        (12, "signed_angle_deg", "nan", r"line 12, column signed_angle_deg: .*not finite"),
    ],
    ids=["non-numeric", "invalid-valve-state", "nan-angle"],
)
def test_bad_cell_names_line_and_column(good_csv, tmp_path, line, column, value, match):
    lines = _lines(good_csv)
    cols = lines[1].split(",")
    cells = lines[line - 1].split(",")
    cells[cols.index(column)] = value
    lines[line - 1] = ",".join(cells)
    with pytest.raises(CalibrationError, match=match):
        load_log(_write(tmp_path, lines))


def test_too_short(good_csv, tmp_path):
    lines = _lines(good_csv)
    # one cycle only: nothing left to validate on
    with pytest.raises(CalibrationError, match=r"1 inflate cycle\(s\).*too short"):
        load_log(_write(tmp_path, lines[: 2 + 21]))
    with pytest.raises(CalibrationError, match=r"10 samples; too short"):
        load_log(_write(tmp_path, lines[: 2 + 10]))


def test_missing_file(tmp_path):
    with pytest.raises(CalibrationError, match="does not exist"):
        load_log(tmp_path / "nope.csv")


def test_pressure_replay_needs_finite_pressures(good_csv, tmp_path):
    lines = _lines(good_csv)
    cols = lines[1].split(",")
    cells = lines[14].split(",")
    cells[cols.index("p2_kpa")] = "nan"
    lines[14] = ",".join(cells)
    log = load_log(_write(tmp_path, lines))  # valves replay does not need them
    with pytest.raises(CalibrationError, match=r"line 15, column p2_kpa"):
        replay_inputs(log, "pressures")
    with pytest.raises(CalibrationError, match=r"replay mode = 'x'"):
        replay_inputs(log, "x")


def test_record_and_its_csv_give_the_same_log(good_csv):
    rec = cycle_record(TwinConfig(), 3, **SHORT)
    a, b = from_record(rec), load_log(good_csv)
    np.testing.assert_allclose(a.angle_rad, b.angle_rad, rtol=1e-8, atol=1e-12)  # 9 digits in CSV
    np.testing.assert_allclose(a.pressure_pa, b.pressure_pa, rtol=1e-8, atol=1e-9)
    np.testing.assert_array_equal(a.valves, b.valves)
    assert a.dt == b.dt and a.cycle_starts.tolist() == b.cycle_starts.tolist()


def test_stale_rig_samples_are_left_out(good_csv, tmp_path):
    """A rig repeats its last reading (time included) with fresh = 0 when none arrived: the row
    keeps its valve state, its measurement is not used, its time goes on the period grid."""
    lines = _lines(good_csv)
    cols = lines[1].split(",")
    held = lines[10].split(",")  # sample 8
    for i in (11, 12, 13):  # samples 9..11 stale copies of sample 8, valves kept
        cells = lines[i].split(",")
        for c in ("time_s", "angle_deg", "signed_angle_deg", "p0_kpa"):
            cells[cols.index(c)] = held[cols.index(c)]
        cells[cols.index("fresh")] = "0"
        lines[i] = ",".join(cells)
    log = load_log(_write(tmp_path, lines))
    assert log.n_stale == 3
    assert log.valid[9:12].tolist() == [False] * 3 and log.valid[8] and log.valid[12]
    np.testing.assert_allclose(log.t[9:12], [0.18, 0.20, 0.22], atol=1e-9)
    assert replay_inputs(log, "valves").times is None  # the period grid: nothing to carry
