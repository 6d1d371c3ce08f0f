"""Real-time scheduling is granted to the loop's process only, and fully given back.

Run in a child process so that the test runner itself is never made real-time. Checked against
what the kernel reports (``os.sched_getscheduler`` per thread in /proc/self/task), not against
the grant's own bookkeeping.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest
from test_rig_support import ROOT, env

CHILD = textwrap.dedent(
    """
    import json, os, subprocess, sys, threading, time
    from twin.rig.realtime import enter_realtime
    def policies():
        return {int(t): os.sched_getscheduler(int(t)) & ~os.SCHED_RESET_ON_FORK
                for t in os.listdir("/proc/self/task")}
    stop = threading.Event()
    early = threading.Thread(target=stop.wait); early.start()
    before = policies()
    grant = enter_realtime("test", [early.native_id])
    during = policies()
    child = subprocess.run([sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                           capture_output=True, text=True).stdout.strip()
    late = threading.Thread(target=stop.wait); late.start()
    grant.release()
    after = policies()
    stop.set(); early.join(); late.join()
    print(json.dumps({"line": grant.line, "before": before, "during": during, "child": int(child),
                      "after": after, "fifo": os.SCHED_FIFO, "other": os.SCHED_OTHER}))
    """
)


def run_child(code: str) -> dict:
    """Run ``code`` in a fresh interpreter; the JSON object it prints."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env(), cwd=ROOT, timeout=60)  # fmt: skip
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux scheduling API")
def test_release_puts_every_thread_back_and_children_never_inherit() -> None:
    r = run_child(CHILD)
    assert set(r["before"].values()) == {r["other"]}
    if "SCHED_FIFO" not in r["line"]:
        pytest.skip(f"SCHED_FIFO not granted here: {r['line']}")
    assert set(r["during"].values()) == {r["fifo"]}, r["during"]  # every thread, main included
    assert r["child"] == r["other"]  # a child process starts at normal priority
    # every thread back at normal priority, the main thread and one started after the grant too
    assert set(r["after"].values()) == {r["other"]}, r["after"]


REFUSED_HALFWAY = textwrap.dedent(
    """
    import gc, json, os, threading
    from twin.rig import realtime
    real, calls = os.sched_setscheduler, []
    def refuse_second(tid, policy, param):
        calls.append(tid)
        if len(calls) == 2 and policy & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO:
            raise PermissionError(1, "Operation not permitted")
        return real(tid, policy, param)
    os.sched_setscheduler = refuse_second
    stop = threading.Event()
    t = threading.Thread(target=stop.wait); t.start()
    grant = realtime.enter_realtime("test", [t.native_id])
    pol = {int(x): os.sched_getscheduler(int(x)) & ~os.SCHED_RESET_ON_FORK
           for x in os.listdir("/proc/self/task")}
    print(json.dumps({"line": grant.line, "policies": pol, "gc_enabled": gc.isenabled(),
                      "other": os.SCHED_OTHER}))
    stop.set(); t.join()
    """
)


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux scheduling API")
def test_refused_halfway_puts_the_switched_threads_back_and_keeps_gc_frozen() -> None:
    r = run_child(REFUSED_HALFWAY)
    if "not permitted" not in r["line"]:
        pytest.skip(f"SCHED_FIFO refused at the first thread here: {r['line']}")
    assert set(r["policies"].values()) == {r["other"]}, r  # the first thread went back
    assert not r["gc_enabled"]  # the loop still runs without GC pauses
    assert "SCHED_FIFO" not in r["line"].split(";")[0]
