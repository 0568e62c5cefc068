"""Numba decorators shared by the hot kernels.

Every compiled kernel in the package has a plain NumPy twin (``*_reference``) that the tests use as an
oracle; the decorators here only fix the compilation flags in one place.

:func:`kernel` compiles a loop over UAVs written with ``prange`` twice: a serial build for small
work and a parallel build for large work. A parallel launch costs a few µs on an idle machine but
can cost 50 µs or more when the cores are busy (measured here), which would dominate a 10-UAV step.
The thread count, the threading layer and the threshold live in :mod:`swarmguard.threads`, which
is imported first so it can set Numba's environment before Numba starts its threads.
"""

from __future__ import annotations

import functools
import types

# first: it sets Numba's environment (pool size, threading layer) before Numba loads
from . import threads as _threads

# isort: split
import numba

__all__ = ["PARALLEL_MIN_N", "jit", "kernel", "prange"]

#: serial helper: on-disk cache so a second process does not recompile, GIL released.
jit = functools.partial(numba.njit, cache=True, nogil=True)
prange = numba.prange
#: cost per UAV of a kernel that states none: keeps the old threshold of 2,048 UAVs for it
DEFAULT_COST = 12
#: below this many UAVs a kernel of the default cost runs its serial build
PARALLEL_MIN_N = -(-_threads.PARALLEL_MIN_WORK // DEFAULT_COST)
_STATE = _threads.STATE


def kernel(fn: types.FunctionType | None = None, *, cost: int = DEFAULT_COST, width=None):
    """Compile a loop over UAVs (``for i in prange(n)``) serial and parallel; calls pick a build by
    their work: N (rows of the first argument) x (``cost`` + the columns of argument number
    ``width``, e.g. the ``[N, k]`` neighbour table). The parallel build runs when the work reaches
    ``threads.STATE.min_work`` and the thread settings allow it (more than one thread, and the
    step's tuner did not pick serial).

    ``cost`` is a rough per-UAV cost in units of one neighbour visited (a rule reads each of k
    neighbours once; the kinematics do a few trigonometric calls per UAV).

    The serial build is compiled from a copy of the function under another qualified name, so the
    two builds keep separate on-disk cache entries. The dispatcher is a plain closure: it runs
    several times per step, and a closure call costs less than a class ``__call__``.
    """
    if fn is None:
        return functools.partial(kernel, cost=cost, width=width)
    twin = types.FunctionType(
        fn.__code__, fn.__globals__, fn.__name__ + "_serial", fn.__defaults__, fn.__closure__
    )
    twin.__qualname__ = fn.__qualname__ + "_serial"
    twin.__module__ = fn.__module__
    serial = numba.njit(cache=True, nogil=True)(twin)
    parallel = numba.njit(cache=True, nogil=True, parallel=True)(fn)
    state = _STATE

    if width is None:

        def call(*args):
            if state.parallel and args[0].shape[0] * cost >= state.min_work:
                return parallel(*args)
            return serial(*args)

    else:

        def call(*args):
            if state.parallel and args[0].shape[0] * (cost + args[width].shape[1]) >= (
                state.min_work
            ):
                return parallel(*args)
            return serial(*args)

    functools.update_wrapper(call, fn)
    call.serial, call.parallel = serial, parallel
    call.cost, call.width = cost, width
    return call
