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
