"""The README's Quick start, first block, group "identify" (tests/readme_walk.py): `twin
identify`, a refit of its log and of another tool's log, and the calibration of the twin to that
log, run as written in a fresh folder."""

from __future__ import annotations

import pytest
from readme_walk import Walk, run_group, walk  # noqa: F401


@pytest.mark.slow
def test_quick_start_identify_commands_run_as_written(walk: Walk) -> None:  # noqa: F811
    assert run_group(walk, "identify") >= 4
