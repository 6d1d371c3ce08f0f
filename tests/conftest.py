"""Suite-wide guard: no test may leave the test process real-time.

A test that runs a rig command in-process (``main([...])``) gets SCHED_FIFO for its loop; if
the policy were not fully given back, every later test and every process the runner starts (the
load test's CPU hogs among them) would run real-time and starve the real-time loops under test.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

# The files that take longest (`pytest --durations=0` on 2 cores), longest first. `.ci/run` hands
# each xdist worker the next file in collection order (`--no-loadscope-reorder`; xdist's own order
# is by test count, which sends these one- or two-test files last), so they start early while
# the short files fill the gaps, and no worker is left alone with one long file at the end.
LONGEST_FIRST = (
    "test_readme_quick_start_identify.py",
    "test_readme_quick_start_compare.py",
    "test_readme_rig_mode.py",
    "test_readme_sim_to_real.py",
    "test_cluster_ray.py",
    "test_twin_warp.py",
    "test_readme_quick_start.py",
    "test_calibration_chambers.py",
    "test_calibration_structure.py",
    "test_calibration_cli.py",
    "test_ident_twin.py",
    "test_rig_cli.py",
    "test_rig_load.py",
    "test_cli_inputs.py",
    "test_rig_onboard_cli.py",
    "test_closed_loop_cli.py",
    "test_viz_commands.py",
    "test_rig_faults.py",
    "test_calibration_coverage.py",
    "test_calibration_fit.py",
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The files of LONGEST_FIRST first, in its order; the rest as collected (a stable sort, so
    each file's tests stay together and in order)."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(Path(str(item.fspath)).name, len(rank)))


def _realtime_threads() -> dict[int, int]:
    out = {}
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return out
    for tid in tids:
        try:
            policy = os.sched_getscheduler(tid) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
        except OSError:  # the thread ended meanwhile
            continue
        if policy in (os.SCHED_FIFO, os.SCHED_RR):
            out[tid] = policy
    return out


@pytest.fixture(autouse=True)
def _no_realtime_left_behind() -> Iterator[None]:
    if not hasattr(os, "sched_getscheduler"):
        yield
        return
    before = _realtime_threads()
    yield
    left = {t: p for t, p in _realtime_threads().items() if t not in before}
    assert not left, f"threads of the test process left real-time (tid: policy): {left}"
