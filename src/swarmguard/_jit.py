"""Numba decorators shared by the hot kernels.

Every compiled kernel in the package has a plain NumPy twin (``*_reference``) that the tests use as an
oracle; the decorators here only fix the compilation flags in one place.
"""

from __future__ import annotations

import functools

import numba

__all__ = ["jit", "pjit", "prange"]

#: serial kernel: on-disk cache so a second process does not recompile, GIL released.
jit = functools.partial(numba.njit, cache=True, nogil=True)
#: kernel parallel over UAVs (``prange``); ~4 µs launch cost, so fine from N = 1 up.
pjit = functools.partial(numba.njit, cache=True, nogil=True, parallel=True)
prange = numba.prange
