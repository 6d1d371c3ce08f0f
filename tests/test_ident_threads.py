"""The single-BLAS-thread guard restores the thread counts it changed, also when nested."""

from __future__ import annotations

import numpy as np
import pytest

import twin.ident._threads as threads


def counts():
    return [int(get()) for _, get in threads._libs or []]


def test_single_thread_inside_restored_after():
    with threads.single_blas_thread():
        pass
    if not threads._libs:
        pytest.skip("no OpenBLAS found in this process")
    before = counts()
    with threads.single_blas_thread():
        assert counts() == [1] * len(before)
        with threads.single_blas_thread():
            assert counts() == [1] * len(before)
        assert counts() == [1] * len(before)  # the outer block still holds
        np.linalg.qr(np.ones((50, 3)) + np.eye(50, 3))
    assert counts() == before
    with pytest.raises(RuntimeError), threads.single_blas_thread():
        raise RuntimeError("boom")
    assert counts() == before
