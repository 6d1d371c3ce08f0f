"""Ask the OS for what a 50 Hz loop needs: real-time priority, locked memory, no GC pauses.

Everything is optional and best effort: :func:`enter_realtime` tries SCHED_FIFO for the given
threads (``os.sched_setscheduler``), else a lower nice level, locks the process's memory
(``mlockall`` via ctypes, only where it cannot make later allocations fail) and freezes the
garbage collector; it returns a :class:`RealtimeGrant` whose ``line`` says what was granted and
whose ``release()`` puts every thread's scheduling and the GC back. Child processes never
inherit the real-time policy (SCHED_RESET_ON_FORK). Nothing here raises.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import resource
import threading
from dataclasses import dataclass, field

FIFO_PRIORITY = 10  # low among real-time priorities: above every normal process, below the kernel's
# The virtual rig runs one below the host: both on one machine, the host is what is under test,
# and a physics step of the emulator must never delay it (equal SCHED_FIFO priorities never
# preempt each other).
EMULATOR_FIFO_PRIORITY = FIFO_PRIORITY - 1
NICE_BOOST = -10
_RESET_ON_FORK = getattr(os, "SCHED_RESET_ON_FORK", 0)  # children start at normal priority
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
    _gc_held: bool = False  # frozen now (gc_frozen stays what was granted, for the run's record)
    _before: dict[int, tuple[int, int]] = field(default_factory=dict)  # tid -> (policy, prio)
    _default: tuple[int, int] = (0, 0)  # the calling thread's policy before: for newer threads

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
        re-enable the garbage collector. Every thread of the process is put back, also one
        started after :func:`enter_realtime` (it gets the calling thread's old policy)."""
        self._restore_scheduling()
        if self._gc_held:
            gc.unfreeze()
            if self._gc_was_enabled:
                gc.enable()
            self._gc_held = False

    def _restore_scheduling(self) -> None:
        if not self._before:
            return
        for tid in sorted(set(self._before) | set(_process_threads())):
            policy, prio = self._before.get(tid, self._default)
            try:
                if os.sched_getscheduler(tid) & ~_RESET_ON_FORK != policy & ~_RESET_ON_FORK:
                    os.sched_setscheduler(tid, policy, os.sched_param(prio))
            except OSError:  # the thread has ended
                pass
        self._before.clear()


def _schedule(tids: list[int], grant: RealtimeGrant, fifo: bool = True,
              priority: int = FIFO_PRIORITY) -> None:  # fmt: skip
    """SCHED_FIFO for ``tids`` (native thread ids, each once), with SCHED_RESET_ON_FORK: a child
    process (a compiler, a viewer, a test's helper) must not inherit a real-time policy, or its
    computing would starve every other real-time thread on the machine."""
    if not fifo:
        grant.notes.append("SCHED_FIFO not requested")
    elif hasattr(os, "sched_setscheduler"):
        try:
            before = {t: (os.sched_getscheduler(t), os.sched_getparam(t).sched_priority)
                      for t in tids}  # fmt: skip
            grant._default = before.get(threading.get_native_id(), (os.SCHED_OTHER, 0))
            for tid in tids:
                os.sched_setscheduler(tid, os.SCHED_FIFO | _RESET_ON_FORK, os.sched_param(priority))
                grant._before[tid] = before[tid]
            grant.scheduling = f"SCHED_FIFO priority {priority}"
            return
        except (OSError, AttributeError) as exc:
            grant._restore_scheduling()  # the threads already switched go back; GC stays frozen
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


def enter_realtime(who: str, thread_ids: list[int] | None = None, enabled: bool = True,
                   fifo: bool = True, priority: int = FIFO_PRIORITY) -> RealtimeGrant:  # fmt: skip
    """Best-effort real-time set-up for all threads of the process (and ``thread_ids``).
    ``fifo=False``: a nice boost only, for a loop that computes most of the time (a busy
    SCHED_FIFO process starves everything else on the core and is throttled by the kernel).
    ``priority``: the SCHED_FIFO priority (1-99; the rig host's is ``FIFO_PRIORITY``)."""
    grant = RealtimeGrant(who)
    if not enabled:
        grant.notes.append("not requested")
        return grant
    # the slow part (a full collection, locking pages) at normal priority, before the switch: at
    # real-time priority it would hold a core against every other real-time thread
    _lock_memory(grant)
    gc.collect()
    gc.freeze()
    grant._gc_was_enabled = gc.isenabled()
    gc.disable()
    grant.gc_frozen = grant._gc_held = True
    # every thread of the process, not only the loop's: a normal-priority thread preempted while
    # it holds the GIL (the log writer, say) would stall the real-time loop (priority inversion).
    # Native ids only, each once: the same thread named twice (as 0 and by its id) would have its
    # real-time policy recorded as the one to go back to.
    tids = {threading.get_native_id(), *(thread_ids or []), *_process_threads()}
    _schedule(sorted(tids), grant, fifo, priority)
    return grant
