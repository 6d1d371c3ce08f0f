"""Explicit SMC gains are checked: both positive, G < delta; one-line ParameterError messages."""

from __future__ import annotations

import pytest

from controllers.base import ControllerError
from controllers.smc_params import SmcParams


@pytest.mark.parametrize(
    ("kw", "needle"),
    [
        ({"boundary_width": 0.0}, "boundary_width = 0.0"),
        ({"switching_gain": 0.0}, "switching_gain = 0.0"),
        ({"switching_gain": -1e-3}, "switching_gain = -0.001"),
        ({"switching_gain": 2e-3, "boundary_width": 1e-3}, "allowed: < boundary_width"),
        ({"switching_gain": 1e-3, "boundary_width": 1e-3}, "allowed: < boundary_width"),
    ],
)
def test_bad_explicit_gains_are_refused(kw, needle):
    with pytest.raises(ControllerError) as exc:
        SmcParams(variant="paper", **kw)
    assert needle in str(exc.value)
    assert "\n" not in str(exc.value)


def test_good_explicit_gains_are_kept():
    p = SmcParams(variant="paper", switching_gain=0.5e-3, boundary_width=1e-3)
    assert (p.switching_gain, p.boundary_width) == (0.5e-3, 1e-3)
