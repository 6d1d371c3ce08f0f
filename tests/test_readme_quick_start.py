"""The README's Quick start, its first block (the twin's commands), run as written by a new user
in a fresh folder (tests/readme_walk.py); the rig blocks: test_readme_rig_mode.py."""

from __future__ import annotations

import pytest
from readme_walk import Walk, bash_blocks, commands, run_blocks, section, walk  # noqa: F401


@pytest.mark.slow
def test_quick_start_runs_as_written(walk: Walk) -> None:  # noqa: F811
    assert run_blocks(walk, "Quick start", 0, 1) == 1


def test_the_walk_reads_the_readme_commands() -> None:
    """The parser itself: continuation lines, comments, every command a `twin` command."""
    cmds = commands("twin a \\\n    --b 1   # note\n# only a comment\ntwin c 'd e'\n")
    assert cmds == [["twin", "a", "--b", "1"], ["twin", "c", "d e"]]
    for title in ("Quick start", "Sim-to-real: calibrate the twin to your robot"):
        for block in bash_blocks(section(title)):
            for argv in commands(block):
                assert argv[0] == "twin", argv
