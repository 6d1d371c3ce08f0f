"""Manufacturing asymmetry in ``twin trajectory``: the off-plane vibration of the paper's fig. 9."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_twin_body import _section_by_quadrature

from controllers.open_loop import OpenLoop, OpenLoopParams
from twin.experiments.trajectory import TrajectorySpec, off_plane, run_trajectory
from twin.physics.config import BodyConfig, TwinConfig
from twin.physics.twin_plant import TwinPlant

STIFF_SECTOR_1 = BodyConfig(wall_stiffness_deviation=(0, 0.3, 0, 0, 0, 0))
SPEC = TrajectorySpec(chambers=(0, 2, 4), release_s=0.6)


def _run(body: BodyConfig):
    plant = TwinPlant(TwinConfig(body=body))
    run = run_trajectory(plant, lambda: OpenLoop(OpenLoopParams(dt=0.02)), SPEC, name="ol")
    return plant, run


def _small_bend_azimuth_shift_deg(b: BodyConfig, chamber: int) -> float:
    """Bend azimuth minus the chamber's plane (deg) from the section by quadrature (tests of
    the body): a chamber force at its centre, rotation K^-1 tau."""
    c, k = _section_by_quadrature(b, nr=400, nt=720)
    a = math.radians(60 * chamber)
    d0 = b.chamber_radius_m * np.array([math.cos(a), math.sin(a)]) - c
    theta = np.linalg.solve(k, np.array([d0[1], -d0[0]]))
    direction = math.atan2(-theta[0], theta[1])
    return math.degrees(math.remainder(direction - a - math.pi, 2 * math.pi))


def test_off_plane_of_a_path_in_and_across_the_plane():
    # chamber 1's plane: bends toward 240 deg; a tilt toward 330 deg is wholly across it
    off = off_plane(1, [0.1, 0.2], [math.radians(240), math.radians(330)])
    assert off["off_plane_deg"] == pytest.approx(math.degrees(0.2), rel=1e-12)
    assert math.isnan(off["off_plane_mm"])
    tip = np.array([[0.0, 0.0, 0.1], [0.003 * math.cos(math.radians(-30)),
                                      0.003 * math.sin(math.radians(-30)), 0.1]])  # fmt: skip
    # across = +90 deg from 240 deg = 330 deg = -30 deg
    assert off_plane(1, [0, 0], [0, 0], tip)["off_plane_mm"] == pytest.approx(3.0, rel=1e-12)


def test_a_stiffer_wall_sector_makes_the_releases_leave_their_plane():
    plant, run = _run(STIFF_SECTOR_1)
    assert plant.props.bending.neutral_axis_m[1] > 0  # the run uses the deviation
    _, sym = _run(BodyConfig())
    sym_off = [abs(ph["off_plane"]["off_plane_deg"]) for ph in sym.meta["phases"]]
    assert max(sym_off) < 0.1  # the Cardan pair's residual only
    offs = {ph["chamber"]: ph for ph in run.meta["phases"]}
    # mirror symmetry of the section about the plane through chambers 1 and 4: the release
    # of chamber 4 stays in its plane, those of 0 and 2 leave it by equal and opposite amounts
    assert abs(offs[4]["off_plane"]["off_plane_deg"]) < 0.1
    a0, a2 = offs[0]["off_plane"]["off_plane_deg"], offs[2]["off_plane"]["off_plane_deg"]
    assert a0 == pytest.approx(-a2, rel=0.05)
    assert abs(a0) > 10 * max(sym_off)
    for c in (0, 2):
        i0 = offs[c]["release_index"]
        away = math.radians(60 * c + 180)
        shift = math.degrees(math.remainder(run.direction_rad[i0] - away, 2 * math.pi))
        expected = _small_bend_azimuth_shift_deg(STIFF_SECTOR_1, c)
        # the sign and size of the small-bend section estimate (-4.1 deg for chamber 0); the
        # release starts from a ~46 deg bend under gravity, which turns it less
        assert math.copysign(1, shift) == math.copysign(1, expected)
        assert 0.5 * abs(expected) < abs(shift) < 1.1 * abs(expected)
        # the plate centre leaves the plane on the same side as the tilt
        assert offs[c]["off_plane"]["off_plane_mm"] * shift > 0
