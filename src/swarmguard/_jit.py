"""Numba decorators shared by the hot kernels.

Every compiled kernel in the package has a plain NumPy twin (``*_reference``) that the tests use as an
oracle; the decorators here only fix the compilation flags in one place.

:func:`kernel` compiles a loop over UAVs written with ``prange`` twice: a serial build for small N and a
parallel build for large N. A parallel launch costs a few µs on an idle machine but can cost 50 µs or
more when the cores are busy (measured here), which would dominate a 10-UAV step.
"""

from __future__ import annotations

import functools
import types

import numba

__all__ = ["PARALLEL_MIN_N", "jit", "kernel", "prange"]

#: serial helper: on-disk cache so a second process does not recompile, GIL released.
jit = functools.partial(numba.njit, cache=True, nogil=True)
prange = numba.prange
#: below this many UAVs a kernel runs its serial build
PARALLEL_MIN_N = 2048


def kernel(fn: types.FunctionType):
    """Compile a loop over UAVs (``for i in prange(n)``) serial and parallel; calls pick a build by
    the length of the first argument (N rows).

    The serial build is compiled from a copy of the function under another qualified name, so the
    two builds keep separate on-disk cache entries. The dispatcher is a plain closure: it runs
    several times per step, and a closure call costs less than a class ``__call__``.
    """
    twin = types.FunctionType(
        fn.__code__, fn.__globals__, fn.__name__ + "_serial", fn.__defaults__, fn.__closure__
    )
    twin.__qualname__ = fn.__qualname__ + "_serial"
    twin.__module__ = fn.__module__
    serial = numba.njit(cache=True, nogil=True)(twin)
    parallel = numba.njit(cache=True, nogil=True, parallel=True)(fn)

    def call(*args):
        return (parallel if args[0].shape[0] >= PARALLEL_MIN_N else serial)(*args)

    functools.update_wrapper(call, fn)
    call.serial, call.parallel = serial, parallel
    return call
