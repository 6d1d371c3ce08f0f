"""The README's rig mode and on-board blocks (Quick start, blocks 2 on), run as written against
the virtual rig: ``twin emulate`` in terminal 1, the rest in terminal 2 (tests/readme_walk.py)."""

from __future__ import annotations

import pytest
from readme_walk import Walk, run_blocks, walk  # noqa: F401


@pytest.mark.slow
def test_rig_mode_and_on_board_run_as_written(walk: Walk) -> None:  # noqa: F811
    assert run_blocks(walk, "Quick start", 1) >= 2  # rig mode, on the board
