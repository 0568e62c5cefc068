"""Fixtures shared by the test modules."""

from __future__ import annotations

import numba
import pytest

from swarmguard import threads


@pytest.fixture
def two_threads():
    """The kernels on 2 threads, the tuner off, for the test (skipped with fewer Numba threads)."""
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs 2 Numba threads")
    before = (threads.get_threads(), threads.STATE.tune)
    threads.set_threads(2, tune=False)
    yield
    threads.set_threads(before[0], tune=before[1])
