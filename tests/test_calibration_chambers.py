"""Every chamber: the six-chamber experiment recovers a secret asymmetry (issue 24, item 3).

A robot whose chambers differ in area (secret, chamber 0 the reference: the logs see each
chamber's bend gain relative to the others; the common scale goes with E) plays the paper's
cycles on each chamber in turn (``twin identify --chamber i``, here ``cycle_record``). One
calibration over the six logs fits E, the damping, the latency and the five relative area
deviations. Checked against the generating values: each deviation to 0.005, inside its
reported interval, and the asymmetry pattern (differences between chambers, whose common-mode
uncertainty from the structure cancels) resolved beyond its 95 % interval. Through the command
line (``--data`` six times) the figure and the recording show each chamber.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from twin.calibration import calibrate
from twin.calibration.synthetic import write_cycle_log
from twin.physics.config import TwinConfig

SECRET = (0.0, 0.04, -0.03, 0.05, -0.02, 0.03)
TRUTH = TwinConfig().with_overrides(
    {"body.youngs_modulus_pa": 75e3, "body.chamber_area_deviation": SECRET,
     "sensor.noise_std_rad": math.radians(0.2), "sensor.latency_s": 0.01}
)  # fmt: skip
AREAS = [f"body.chamber_area_deviation[{i}]" for i in range(1, 6)]
KEYS = ["body.youngs_modulus_pa", "body.damping_beta_s", "sensor.latency_s", *AREAS]


@pytest.fixture(scope="module")
def six_logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("six")
    return [
        write_cycle_log(
            TRUTH.with_overrides({"experiment.chamber": c, "sensor.seed": c + 1}), 2,
            d / f"chamber{c}.csv",
        )
        for c in range(6)
    ]  # fmt: skip


@pytest.mark.slow
def test_six_chambers_recover_a_secret_asymmetry(six_logs):
    res = calibrate(six_logs, TwinConfig(), KEYS, n_starts=1)
    ps = res.parameters()
    for i, key in enumerate(AREAS, start=1):
        p = ps[key]
        assert p["determined"] and p["value"] == pytest.approx(SECRET[i], abs=0.005), (key, p)
        lo, hi = p["interval_95"]
        assert lo <= SECRET[i] <= hi, (key, p)
    e = ps["body.youngs_modulus_pa"]
    assert e["interval_95"][0] <= 75e3 <= e["interval_95"][1]
    # the pattern: chamber 3 (+5 %) against chamber 2 (-3 %), beyond the interval's reach
    ident = res.identifiability
    cov = ident.covariance_interval_z
    i2, i3 = KEYS.index(AREAS[1]), KEYS.index(AREAS[2])
    c = np.zeros(len(KEYS))
    c[i3], c[i2] = 1.0, -1.0
    scale = 0.01  # the normalised step of a deviation (parameters.DEVIATION_SCALE)
    diff = ps[AREAS[2]]["value"] - ps[AREAS[1]]["value"]
    half = 2.0 * math.sqrt(float(c @ cov @ c)) * scale
    assert diff == pytest.approx(0.08, abs=0.01) and diff - half > 0.0, (diff, half)
    assert all(p["fit_val_pct"] > 95.0 for p in res.per_log)


@pytest.mark.slow
def test_six_logs_through_the_command_line(six_logs, tmp_path):
    from tests.test_viz import read

    argv = [sys.executable, "-m", "twin.cli", "calibrate"]
    for log in six_logs:
        argv += ["--data", str(log)]
    argv += ["--params", ",".join(KEYS), "--starts", "1", "--max-nfev", "3", "--json",
             "--out", str(tmp_path / "cal")]  # fmt: skip
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    js = json.loads(proc.stdout)
    assert set(js["parameters"]) == set(KEYS) and len(js["log"]) == 6
    full = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    assert [x["chamber"] for x in full["logs"]] == list(range(6))
    assert (tmp_path / "cal" / "calibration.png").read_bytes()[:4] == b"\x89PNG"
    ents = read(tmp_path / "cal" / "calibration.rrd")
    for c in range(6):
        assert f"/plots/deg_off-plane/chamber_{c}_off-plane_measured" in ents, sorted(ents)


def test_a_symmetric_robots_deviation_fitted_near_zero_is_determined(tmp_path):
    """A symmetric robot (the default twin, every deviation 0) plays two cycles on chamber 0,
    then on chamber 3; chamber 3's area deviation relative to chamber 0 is fitted with E and
    the damping from a start 13 % and 18 % off. Its estimate is noise only, inside one std of
    the truth 0 for this seed (the old rule, std > |value|, called it undetermined), but its
    std is far inside its prior (area sigma 0.03): the logs say "no deviation", determined."""
    logs = [
        write_cycle_log(
            TwinConfig().with_overrides({"experiment.chamber": c, "sensor.seed": 20 + c,
                                         "sensor.noise_std_rad": math.radians(0.2)}),
            2, tmp_path / f"chamber{c}.csv",
        )
        for c in (0, 3)
    ]  # fmt: skip
    start = TwinConfig().with_overrides(
        {"body.youngs_modulus_pa": 60e3, "body.damping_beta_s": 0.026}
    )
    key = "body.chamber_area_deviation[3]"
    res = calibrate(logs, start, ["body.youngs_modulus_pa", "body.damping_beta_s", key],
                    n_starts=1, consider=False)  # fmt: skip
    p = res.parameters()[key]
    assert abs(p["value"]) < 0.005 and 0.0 < p["std"] < 0.03, p
    assert abs(p["value"]) < p["std"], p  # this seed: what the old rule flagged
    assert p["determined"] and key not in res.to_json()["undetermined"], p
    assert not any(key in w for w in res.warnings), res.warnings
