"""``twin robustness`` on a small N: deterministic for a seed whatever the number of workers,
every file written, the recording readable, bad input refused in one line."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from rerun.chunk import RrdReader

from twin.cli.main import main
from twin.experiments.robustness import RANGES, draw_config
from twin.physics.config import TwinConfig

ARGS = ["robustness", "--draws", "4", "--seed", "7", "--no-pid", "--json"]


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    out = {}
    for workers in (1, 2):
        folder = tmp_path_factory.mktemp(f"w{workers}")
        import contextlib
        import io

        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            assert main([*ARGS, "--workers", str(workers), "--out", str(folder)]) == 0
        out[workers] = (json.loads(buf.getvalue()), folder)
    return out


def test_same_seed_same_json_for_one_or_two_workers(two_runs):
    a, b = (dict(two_runs[w][0]) for w in (1, 2))
    a.pop("run_folder"), b.pop("run_folder")
    assert a == b
    assert len(a["rows"]) == 4 * 3 and a["summary"]["open"]["draws"] == 4


def test_files_exist_and_the_recording_reads_back(two_runs):
    _info, folder = two_runs[2]
    for name in ("robustness.csv", "robustness.json", "robustness.png", "robustness.rrd"):
        assert (folder / name).stat().st_size > 0, name
    with open(folder / "robustness.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 12 and {"draw", "controller", "youngs_modulus"} <= set(rows[0])
    paths = {c.entity_path for c in RrdReader(folder / "robustness.rrd").stream()}
    assert sum("draw_" in p for p in paths) == 12  # every controller's response of every draw


def test_draws_are_uniform_within_the_ranges_and_seeded_per_draw():
    nom = TwinConfig()
    cfg3, f3 = draw_config(nom, 7, 3)
    assert draw_config(nom, 7, 3)[1] == f3  # the draw alone fixes it (not the worker)
    assert draw_config(nom, 8, 3)[1] != f3
    for name, (keys, lo, hi) in RANGES.items():
        assert lo <= f3[name] <= hi, name
        section, field = keys[0].split(".")
        np.testing.assert_allclose(
            getattr(getattr(cfg3, section), field),
            getattr(getattr(nom, section), field) * f3[name],
            rtol=1e-12,
        )


def test_bad_draws_is_one_line_exit_2(capsys):
    assert main(["robustness", "--draws", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--draws" in err[0]


def test_wide_ranges_draw_inside_the_wide_envelope_and_the_json_names_them(tmp_path, capsys):
    from twin.experiments.robustness import RANGE_SETS

    wide = RANGE_SETS["wide"]
    assert (wide["youngs_modulus"][1:], wide["damping"][1:], wide["plate_mass"][1:]) == (
        (0.7, 1.3),
        (0.55, 1.45),
        (0.2, 1.8),
    )
    plates = [draw_config(TwinConfig(), 3, i, ranges=wide)[1]["plate_mass"] for i in range(40)]
    assert min(plates) < 0.5 and max(plates) > 1.5  # beyond the default 0.5 .. 1.5
    assert all(0.2 <= p <= 1.8 for p in plates)
    args = ["robustness", "--draws", "2", "--seed", "3", "--no-pid", "--json", "--ranges", "wide"]
    assert main([*args, "--workers", "1", "--out", str(tmp_path), "--no-rrd"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["range_set"] == "wide" and info["ranges"]["plate_mass"]["lo"] == 0.2
    assert [d["plate_mass"] for d in info["draw_factors"]] == pytest.approx(plates[:2], rel=1e-12)
    for row in info["rows"]:
        assert {"last_p2p_deg", "last_switches_per_s", "limit_cycle"} <= set(row)
        assert (row["tracking_rms_deg"] is None) == (row["controller"] == "open")
    assert "limit_cycles" in info["summary"]["smc_b25"]


def test_unknown_range_set_is_one_line_exit_2(capsys):
    assert main(["robustness", "--ranges", "huge"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--ranges" in err[0]
