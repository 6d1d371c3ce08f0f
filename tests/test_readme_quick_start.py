"""The README's Quick start, its first block (the twin's commands), run as written by a new user
in fresh folders (tests/readme_walk.py), in three groups side by side: the twin's own commands
here, identification and calibration in test_readme_quick_start_identify.py, the comparisons in
test_readme_quick_start_compare.py; the rig blocks: test_readme_rig_mode.py."""

from __future__ import annotations

import pytest
from readme_walk import (  # noqa: F401
    QUICK_START_GROUPS,
    Walk,
    bash_blocks,
    commands,
    quick_start_group,
    run_group,
    section,
    walk,
)


@pytest.mark.slow
def test_quick_start_twin_commands_run_as_written(walk: Walk) -> None:  # noqa: F811
    assert run_group(walk, "twin") >= 8


def test_the_groups_hold_every_quick_start_command() -> None:
    """Each command of the block in exactly one group (a new subcommand must be given one), and
    each group's placeholders produced inside it."""
    argvs = commands(bash_blocks(section("Quick start"))[0])
    groups = [quick_start_group(a) for a in argvs]  # StopIteration: a command in no group
    assert set(groups) == set(QUICK_START_GROUPS)
    for g in QUICK_START_GROUPS:
        mine = [" ".join(a) for a, gg in zip(argvs, groups, strict=True) if gg == g]
        for i, line in enumerate(mine):
            for need, maker in (
                ("runs/identify-<time>", "twin identify"),
                ("runs/compare-<time>", "twin compare"),
                ("other.csv", "twin identify"),
                ("pid.json", "twin tune"),
            ):
                if need in line and not line.startswith("twin tune"):
                    assert any(m.startswith(maker) for m in mine[:i]), (g, line)  # fmt: skip


def test_the_walk_reads_the_readme_commands() -> None:
    """The parser itself: continuation lines, comments, every command a `twin` command."""
    cmds = commands("twin a \\\n    --b 1   # note\n# only a comment\ntwin c 'd e'\n")
    assert cmds == [["twin", "a", "--b", "1"], ["twin", "c", "d e"]]
    for title in ("Quick start", "Sim-to-real: calibrate the twin to your robot"):
        for block in bash_blocks(section(title)):
            for argv in commands(block):
                assert argv[0] == "twin", argv
