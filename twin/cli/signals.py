"""SIGINT and SIGTERM for the ``twin`` program: a clean end at any moment, start-up included.

While the program starts (its imports, the parser) a signal is only recorded: raised inside the
import machinery it would be swallowed ("Exception ignored in a module lock's callback") or come
out as "ImportError: initialization failed". :func:`arm` then raises it where ``twin.cli.main``
unwinds cleanly, and from there on a signal raises :class:`Interrupted` (a KeyboardInterrupt)
at once. A forked worker that inherited the handler dies of the signal, quietly. Standard
library only, and few of it (``os``, ``signal``, ``sys``, ``threading``): ``twin.cli`` installs
it before anything heavy is imported.
"""

from __future__ import annotations

import os
import signal
import sys
import threading

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM in the main process: unwinds like Ctrl-C, with the signal's name."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


_STATE: dict[str, object] = {"pid": os.getpid(), "defer": False, "pending": None}


def _on_signal(signum: int, frame: object) -> None:
    if os.getpid() != _STATE["pid"]:  # a forked worker: die of the signal, quietly
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
        return
    name = signal.Signals(signum).name
    reason = f"{name} (Ctrl-C)" if signum == signal.SIGINT else name
    if _STATE["defer"]:
        _STATE["pending"] = _STATE["pending"] or reason
        return
    raise Interrupted(reason)


def running_as_program() -> bool:
    """True when the interpreter runs the ``twin`` program (``twin ...``, ``python -m twin.cli``)
    rather than a program that imports the package (a test runner, a script)."""
    first = sys.argv[0] if sys.argv else ""
    return first == "-m" or os.path.basename(first) == "twin"


def install(defer: bool) -> dict[int, object]:
    """Our handlers (main thread only), deferring or raising; returns the previous handlers."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    _STATE.update(pid=os.getpid(), defer=defer)
    return {sig: signal.signal(sig, _on_signal) for sig in SIGNALS}


def arm() -> None:
    """From now on a signal raises at once; one that came while deferred is raised now."""
    _STATE["defer"] = False
    pending, _STATE["pending"] = _STATE["pending"], None
    if pending:
        raise Interrupted(pending)


def restore(old: dict[int, object], ignore: bool) -> None:
    """The previous handlers back, or (``ignore``: the program is ending) signals ignored."""
    for sig, handler in old.items():
        if handler is _on_signal:  # installed at import: nothing of the caller's to give back
            handler = signal.SIG_IGN if ignore else signal.default_int_handler
        signal.signal(sig, signal.SIG_IGN if ignore else handler)
