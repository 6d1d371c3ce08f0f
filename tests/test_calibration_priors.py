"""The consider priors of the robust interval are typed options (issue 24 follow-up): the
command line sets them with units and refuses bad values in one line; a prior's size is the
deviation its consider twin is built with, 0 leaves the term out, and the analytic sensor-bias
term scales the structure std linearly (checked on a fit with that term alone)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.calibration import calibrate
from twin.calibration.structure import consider_terms
from twin.calibration.synthetic import write_cycle_log
from twin.cli.main import main
from twin.physics.config import ConfigError, TwinConfig
from twin.physics.consider import ConsiderPriors


@pytest.mark.parametrize(
    ("flag", "value", "allowed"),
    [("--consider-area-sigma", "0.6", "<= 0.5"), ("--consider-radius-sigma", "-0.01", ">= 0"),
     ("--consider-wall-sigma", "nan", "<= 0.5"), ("--consider-bias-deg", "11", "<= 10 deg")],
)  # fmt: skip
def test_bad_prior_is_one_line_and_exit_2(tmp_path, capsys, flag, value, allowed):
    log = tmp_path / "log.csv"
    log.write_text("not read: the flags are checked first\n")
    rc = main(["calibrate", "--data", str(log), flag, value, "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and flag in err and allowed in err, err
    assert not (tmp_path / "run").exists()


def test_help_shows_each_prior_with_its_unit_and_default(capsys):
    try:
        rc = main(["calibrate", "--help"])  # twin.cli.main turns argparse's exit into a code
    except SystemExit as exc:
        rc = exc.code
    out = " ".join(capsys.readouterr().out.split())
    assert rc == 0
    for text in ("--consider-area-sigma", "(relative) (default 0.03;", "a few % plausible",
                 "--consider-bias-deg", "deg (default 0.2;", "--no-consider-shear"):  # fmt: skip
        assert text in out, text


def test_priors_validate_in_si():
    with pytest.raises(ConfigError, match=r"consider.bias_sigma_rad"):
        ConsiderPriors(bias_sigma_rad=1.0)  # 57 deg


def test_a_prior_is_the_deviation_its_twin_is_built_with_and_zero_drops_it():
    pr = ConsiderPriors(area_sigma=0.07, radius_sigma=0.0, wall_sigma=0.01, shear=False)
    terms = {t.name: t for t in consider_terms([2], pr)}
    assert sorted(terms) == sorted(
        [f"body.chamber_area_deviation[{i}]" for i in (1, 2, 3)]
        + [f"body.wall_stiffness_deviation[{i}]" for i in (1, 2, 3)]
        + ["body.n_segments x2", "sensor.bias_rad"]
    )
    built = terms["body.chamber_area_deviation[3]"].build(TwinConfig())
    assert built.body.chamber_area_deviation == pytest.approx((0, 0, 0, 0.07, 0, 0), abs=1e-15)
    built = terms["body.wall_stiffness_deviation[1]"].build(TwinConfig())
    assert built.body.wall_stiffness_deviation == pytest.approx((0, 0.01, 0, 0, 0, 0), abs=1e-15)


def test_bias_term_alone_scales_the_structure_std_linearly(tmp_path):
    cfg = TwinConfig().with_overrides({"sensor.noise_std_rad": math.radians(0.2), "sensor.seed": 5})
    log = write_cycle_log(cfg, 3, tmp_path / "log.csv")
    keys = ["body.youngs_modulus_pa", "body.damping_beta_s"]
    only_bias = {"area_sigma": 0.0, "radius_sigma": 0.0, "wall_sigma": 0.0,
                 "segments": False, "shear": False}  # fmt: skip
    stds = []
    for deg in (0.2, 0.6):
        pr = ConsiderPriors(bias_sigma_rad=math.radians(deg), **only_bias)
        res = calibrate(log, TwinConfig(), keys, n_starts=1, consider_priors=pr)
        ident = res.identifiability
        assert list(ident.structure_terms) == ["sensor.bias_rad"]
        stds.append(np.asarray(ident.std_structure))
    # same log, same fit: the bias shift -H^-1 J^T (sigma / y_scale) is linear in sigma
    np.testing.assert_allclose(stds[1], 3.0 * stds[0], rtol=1e-9)
    assert np.all(stds[0] > 0)
