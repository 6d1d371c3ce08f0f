"""Ask the OS for what a 50 Hz loop needs: real-time priority, locked memory, no GC pauses.

Everything is optional and best effort: :func:`enter_realtime` tries SCHED_FIFO for the given
threads (``os.sched_setscheduler``), else a lower nice level, locks the process's memory
(``mlockall`` via ctypes, only where it cannot make later allocations fail) and freezes the
garbage collector; it returns a :class:`RealtimeGrant` whose ``line`` says what was granted and
whose ``release()`` undoes the GC part. Nothing here raises.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import resource
from dataclasses import dataclass, field

FIFO_PRIORITY = 10  # low among real-time priorities: above every normal process, below the kernel's
NICE_BOOST = -10
MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4  # <sys/mman.h> on Linux


@dataclass
class RealtimeGrant:
    """What the OS granted; ``line`` is one human-readable line."""

    who: str
    scheduling: str = "normal"
    memory_locked: bool = False
    gc_frozen: bool = False
    notes: list[str] = field(default_factory=list)
    _gc_was_enabled: bool = True
    _restore: list[tuple[int, int, int]] = field(default_factory=list)  # (tid, policy, prio)

    @property
    def line(self) -> str:
        mem = "memory locked" if self.memory_locked else "memory not locked"
        gcs = "GC frozen and off in the loop" if self.gc_frozen else "GC on"
        extra = f" ({'; '.join(self.notes)})" if self.notes else ""
        return f"{self.who}: real-time: {self.scheduling}; {mem}; {gcs}{extra}"

    def as_dict(self) -> dict[str, object]:
        return {"scheduling": self.scheduling, "memory_locked": self.memory_locked,
                "gc_frozen": self.gc_frozen, "notes": list(self.notes)}  # fmt: skip

    def release(self) -> None:
        """Back to normal scheduling (design work after a run must not run real-time) and
        re-enable the garbage collector."""
        for tid, policy, prio in self._restore:
            try:
                os.sched_setscheduler(tid, policy, os.sched_param(prio))
            except OSError:  # the thread has ended
                pass
        self._restore.clear()
        if self.gc_frozen:
            gc.unfreeze()
            if self._gc_was_enabled:
                gc.enable()
            self.gc_frozen = False


def _schedule(tids: list[int], grant: RealtimeGrant, fifo: bool = True) -> None:
    if not fifo:
        grant.notes.append("SCHED_FIFO not requested")
    elif hasattr(os, "sched_setscheduler"):
        try:
            for tid in tids:
                old = (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
                grant._restore.append((tid, *old))
            grant.scheduling = f"SCHED_FIFO priority {FIFO_PRIORITY}"
            return
        except (OSError, AttributeError) as exc:
            grant.notes.append(f"SCHED_FIFO not permitted: {exc.strerror or exc}")
    try:
        before = os.nice(0)
        if before > NICE_BOOST:
            now = os.nice(NICE_BOOST - before)
            grant.scheduling = f"nice {now}"
        else:
            grant.scheduling = f"nice {before}"
    except (OSError, AttributeError) as exc:
        grant.notes.append(f"nice not permitted: {getattr(exc, 'strerror', exc)}")


def _process_threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return []


def _lock_memory(grant: RealtimeGrant) -> None:
    """mlockall only with CAP_IPC_LOCK (root) or no RLIMIT_MEMLOCK: otherwise MCL_FUTURE could
    make later allocations fail, which is worse than a page fault."""
    try:
        soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    except (OSError, ValueError, AttributeError):
        return
    if os.geteuid() != 0 and soft != resource.RLIM_INFINITY:
        grant.notes.append(f"mlockall skipped: RLIMIT_MEMLOCK {soft} B")
        return
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) == 0:
            grant.memory_locked = True
        else:
            grant.notes.append(f"mlockall failed: {os.strerror(ctypes.get_errno())}")
    except (OSError, AttributeError) as exc:
        grant.notes.append(f"mlockall unavailable: {exc}")


def enter_realtime(who: str, thread_ids: list[int] | None = None,
                   enabled: bool = True, fifo: bool = True) -> RealtimeGrant:  # fmt: skip
    """Best-effort real-time set-up for all threads of the process (and ``thread_ids``).
    ``fifo=False``: a nice boost only, for a loop that computes most of the time (a busy
    SCHED_FIFO process starves everything else on the core and is throttled by the kernel)."""
    grant = RealtimeGrant(who)
    if not enabled:
        grant.notes.append("not requested")
        return grant
    # every thread of the process, not only the loop's: a normal-priority thread preempted while
    # it holds the GIL (the log writer, say) would stall the real-time loop (priority inversion).
    # Threads started later inherit the policy of the thread that starts them.
    _schedule(sorted({0, *(thread_ids or []), *_process_threads()}), grant, fifo)
    _lock_memory(grant)
    gc.collect()
    gc.freeze()
    grant._gc_was_enabled = gc.isenabled()
    gc.disable()
    grant.gc_frozen = True
    return grant
