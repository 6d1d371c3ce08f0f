"""The README's Quick start, first block, group "compare" (tests/readme_walk.py): `twin compare`
(nominal and worn), `twin tune` and the tuned PID beside ZN, `twin view` of a compare folder, run
as written in a fresh folder."""

from __future__ import annotations

import pytest
from readme_walk import Walk, run_group, walk  # noqa: F401


@pytest.mark.slow
def test_quick_start_compare_commands_run_as_written(walk: Walk) -> None:  # noqa: F811
    assert run_group(walk, "compare") >= 5
