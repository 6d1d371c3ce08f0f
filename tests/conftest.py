"""Suite-wide guard: no test may leave the test process real-time.

A test that runs a rig command in-process (``main([...])``) gets SCHED_FIFO for its loop; if
the policy were not fully given back, every later test and every process the runner starts (the
load test's CPU hogs among them) would run real-time and starve the real-time loops under test.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest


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


def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items) -> None:
    """The README walks first (each a user's whole session: the suite's longest tests), then
    the other files that hold slow tests, then the rest, each group in its order (a stable
    sort): under pytest-xdist's ``--dist loadfile`` (``.ci/run``) the long files start while
    the short ones fill the other workers, instead of one long file running alone at the end."""
    slow_files = {item.path for item in items if item.get_closest_marker("slow")}

    def rank(item: pytest.Item) -> int:
        if item.path.name.startswith("test_readme_") and item.path in slow_files:
            return 0
        return 1 if item.path in slow_files else 2

    items.sort(key=rank)
