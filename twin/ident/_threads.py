"""Run BLAS single-threaded for the duration of a block (like ``threadpoolctl``, which the
environment does not have).

The regressions here are tall and thin (1e5 x 7): OpenBLAS's second thread buys nothing on them,
and on a busy 2-core machine its spin-waiting makes a 5 ms fit take 20-100 ms.
"""

from __future__ import annotations

import ctypes
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_SETTERS = (
    "scipy_openblas_set_num_threads64_",
    "scipy_openblas_set_num_threads",
    "openblas_set_num_threads64_",
    "openblas_set_num_threads",
)
_GETTERS = (
    "scipy_openblas_get_num_threads64_",
    "scipy_openblas_get_num_threads",
    "openblas_get_num_threads64_",
    "openblas_get_num_threads",
)
_lock = threading.Lock()
_depth = 0
_libs: list[tuple[object, object]] | None = None
_saved: list[int] = []


def _find() -> list[tuple[object, object]]:
    """(setter, getter) of every OpenBLAS loaded in this process (numpy's and scipy's differ)."""
    found = []
    try:
        with open("/proc/self/maps") as fh:
            fields = [ln.split() for ln in fh]
        paths = {f[-1] for f in fields if len(f) >= 6 and "openblas" in f[-1].rsplit("/", 1)[-1]}
    except OSError:
        return found
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        setter = next((getattr(lib, s) for s in _SETTERS if hasattr(lib, s)), None)
        getter = next((getattr(lib, g) for g in _GETTERS if hasattr(lib, g)), None)
        if setter is not None and getter is not None:
            setter.argtypes, setter.restype = [ctypes.c_int], None
            getter.argtypes, getter.restype = [], ctypes.c_int
            found.append((setter, getter))
    return found


@contextmanager
def single_blas_thread() -> Iterator[None]:
    """Limit every loaded OpenBLAS to one thread inside the block (re-entrant); no-op elsewhere."""
    global _depth, _libs
    with _lock:
        if _libs is None:
            # numpy and scipy (scipy.linalg) are imported by now, so both libraries are mapped.
            _libs = _find()
        if _depth == 0:
            _saved[:] = [int(get()) for _, get in _libs]  # type: ignore[operator]
            for setter, _ in _libs:
                setter(1)  # type: ignore[operator]
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                for (setter, _), n in zip(_libs, _saved, strict=True):
                    setter(n)  # type: ignore[operator]
