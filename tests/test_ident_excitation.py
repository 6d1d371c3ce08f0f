"""Excitation schedules: the paper's inflate-hold-deflate cycle, PRBS and multi-level steps."""

from __future__ import annotations

import numpy as np
import pytest

from twin.ident.data import IdentificationError
from twin.ident.excitation import (
    cycle_schedule,
    make_schedule,
    mls,
    prbs_schedule,
    steps_schedule,
)
from twin.plant import CommandMode, ValveState


def test_cycle_has_paper_period_and_state_sequence():
    s = cycle_schedule(cycles=3, dt=0.02, chamber=4, inflate_s=0.4, hold_s=0.6, exhaust_s=1.0)
    assert len(s) == 300
    assert s.meta["period_samples"] == 100
    assert s.meta["period_s"] == pytest.approx(2.0)
    assert s.cycle_starts.tolist() == [0, 100, 200]
    one = [1] * 20 + [2] * 30 + [3] * 50
    assert s.values.tolist() == one * 3
    c = s.command(25)
    assert c.mode is CommandMode.VALVES
    assert c.values.tolist() == [3, 3, 3, 3, int(ValveState.HOLD), 3]
    cmds = s.commands()
    assert len(cmds) == 300
    assert [int(x.values[4]) for x in cmds] == one * 3
    assert all(np.all(np.delete(x.values, 4) == 3) for x in cmds)


def test_cycle_rejects_durations_off_the_grid():
    with pytest.raises(IdentificationError, match=r"inflate time = 0.41 s is not a non-negative"):
        cycle_schedule(inflate_s=0.41)
    with pytest.raises(IdentificationError, match="chamber = 6"):
        cycle_schedule(chamber=6)


@pytest.mark.parametrize("bits", [5, 7, 9, 11])
def test_mls_is_maximal_length(bits):
    s = mls(bits)
    assert s.size == 2**bits - 1
    assert int(s.sum()) == 2 ** (bits - 1)  # one more 1 than 0
    # Periodic autocorrelation of +-1 chips is -1 at every non-zero shift for an m-sequence.
    x = 2.0 * s - 1.0
    ac = [float(x @ np.roll(x, k)) for k in range(1, s.size)]
    np.testing.assert_array_equal(ac, -1.0)


def test_prbs_bounded_and_two_level():
    p_max = 40e3
    s = prbs_schedule(duration_s=30.0, dt=0.02, chamber=1, p_max_pa=p_max, chip_s=0.1)
    assert len(s) == 1500
    assert s.values.min() >= 0.0 and s.values.max() <= p_max
    assert set(np.unique(s.values).tolist()) == {0.2 * p_max, 0.8 * p_max}
    runs = np.diff(np.flatnonzero(np.diff(s.values) != 0))
    assert runs.min() >= 5  # chips of 0.1 s at 0.02 s
    c = s.command(0)
    assert c.mode is CommandMode.PRESSURE
    assert c.values[1] == s.values[0] and np.count_nonzero(c.values) == 1
    full = prbs_schedule(p_max_pa=p_max, low_pa=0.0, high_pa=p_max)
    assert full.values.min() == 0.0 and full.values.max() == p_max
    with pytest.raises(IdentificationError, match="PRBS levels"):
        prbs_schedule(p_max_pa=p_max, high_pa=1.1 * p_max)


def test_steps_bounded_levels_and_holds():
    s = steps_schedule(
        duration_s=60.0, dt=0.02, p_max_pa=30e3, levels=4, hold_min_s=0.3, hold_max_s=1.5, seed=3
    )
    assert len(s) == 3000
    assert s.values.min() >= 0.0 and s.values.max() <= 30e3
    assert set(np.unique(s.values)) <= set(np.linspace(0, 30e3, 4))
    assert len(np.unique(s.values)) == 4
    change = np.flatnonzero(np.diff(s.values) != 0)
    assert np.diff(change).min() >= 15 and np.diff(change).max() <= 75


def test_make_schedule_by_name():
    assert make_schedule("prbs", duration_s=2.0).kind == "prbs"
    with pytest.raises(IdentificationError, match="excitation = 'sine'; allowed: cycle, prbs"):
        make_schedule("sine")
