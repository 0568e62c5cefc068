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
import hashlib
import logging
import types
from pathlib import Path

# first: it sets Numba's environment (pool size, threading layer) before Numba loads
from . import threads as _threads

# isort: split
import numba

__all__ = ["PARALLEL_MIN_N", "jit", "kernel", "prange", "source_digest"]

_LOG = logging.getLogger(__name__)
_ROOT = Path(__file__).resolve().parent


@functools.cache
def source_digest() -> str:
    """SHA-256 (16 hex digits) of every ``.py`` file of the package, paths included."""
    h = hashlib.sha256()
    for path in sorted(_ROOT.rglob("*.py")):
        h.update(path.relative_to(_ROOT).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _stamp_with_the_package() -> bool:
    """Make the on-disk cache of the package's kernels stale whenever any source file of the
    package changes, not only the kernel's own file.

    Numba keys a cached function on its own file's stamp. A kernel that calls kernels of other
    files (``rules.fused`` calls every rule's) then keeps running their old code from the cache
    after they are edited, until its own file changes: measured here, an edit of
    ``rules/evasion.py`` left the fused step flying the previous evasion rule. Each of Numba's
    cache locators is given a twin, tried first, that serves the package's files only and adds
    :func:`source_digest` to the stamp. Returns False (caching as Numba does it) if this Numba
    has no such hook."""
    try:
        from numba.core.caching import CacheImpl
    except ImportError:  # pragma: no cover - another Numba layout
        return False
    classes = getattr(CacheImpl, "_locator_classes", None)
    if not isinstance(classes, list):  # pragma: no cover
        return False
    if any(getattr(c, "_swarmguard", False) for c in classes):
        return True
    twins = []
    for base in classes:
        if not hasattr(base, "get_source_stamp") or not hasattr(base, "from_function"):
            continue  # pragma: no cover

        def from_function(cls, py_func, py_file, _base=base):
            try:
                inside = Path(py_file).resolve().is_relative_to(_ROOT)
            except (OSError, ValueError):
                return None
            return _base.from_function.__func__(cls, py_func, py_file) if inside else None

        def get_source_stamp(self, _base=base):
            return (_base.get_source_stamp(self), source_digest())

        twins.append(type("Package" + base.__name__, (base,), {
            "_swarmguard": True, "from_function": classmethod(from_function),
            "get_source_stamp": get_source_stamp,
        }))  # fmt: skip
    classes[:0] = twins
    _LOG.debug("kernel caches stamped with the package's sources (%s)", source_digest())
    return True


_stamp_with_the_package()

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
