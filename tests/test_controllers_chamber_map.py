"""Signed command <-> chamber pressures (controllers.chamber_map)."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.base import ParameterError
from controllers.chamber_map import ChamberMap


def test_opposite_chambers() -> None:
    assert ChamberMap(4).opposite_chamber == 1
    assert [ChamberMap(c).opposite_chamber for c in range(6)] == [3, 4, 5, 0, 1, 2]


def test_pressures_and_round_trip() -> None:
    m = ChamberMap(4)
    np.testing.assert_array_equal(m.pressures(12e3), [0, 0, 0, 0, 12e3, 0])
    np.testing.assert_array_equal(m.pressures(-5e3), [0, 5e3, 0, 0, 0, 0])
    np.testing.assert_array_equal(m.pressures(0.0), np.zeros(6))
    for u in (-60e3, -1.5, 0.0, 3.25, 60e3):
        assert m.signed_input(m.pressures(u)) == u
    closed = ChamberMap(4, opposite=False)
    np.testing.assert_array_equal(closed.pressures(-5e3), np.zeros(6))
    for u in (-60e3, 0.0, 7e3):
        assert closed.signed_input(closed.pressures(u)) == max(u, 0.0)
    assert m.command_limits(60e3) == (-60e3, 60e3)
    assert closed.command_limits(60e3) == (0.0, 60e3)


def test_validation() -> None:
    with pytest.raises(ParameterError, match=r"chamber = 6; allowed: integer 0\.\.5"):
        ChamberMap(6)
    with pytest.raises(ParameterError, match="n_chambers = 5"):
        ChamberMap(0, n_chambers=5)
    with pytest.raises(ParameterError, match="u_pa = nan"):
        ChamberMap(0).pressures(float("nan"))
    with pytest.raises(ParameterError, match=r"pressures shape = \(5,\)"):
        ChamberMap(0).signed_input(np.zeros(5))
    p = np.zeros(6)
    p[3] = np.nan
    with pytest.raises(ParameterError, match="allowed: finite"):
        ChamberMap(0).signed_input(p)
    assert ChamberMap(0, opposite=False).signed_input(p) == 0.0  # opposite not used
