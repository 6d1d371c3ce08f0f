"""The README's Sim-to-real workflow, run as written against the virtual rig standing in for a
robot made different from the paper preset (tests/readme_walk.py)."""

from __future__ import annotations

import pytest
from readme_walk import Walk, run_blocks, walk  # noqa: F401


@pytest.mark.slow
def test_sim_to_real_runs_as_written(walk: Walk) -> None:  # noqa: F811
    assert run_blocks(walk, "Sim-to-real: calibrate the twin to your robot") == 2
