"""How many threads the compiled kernels use, on which threading layer, and when they go parallel.

The kernels' parallel builds (``_jit.kernel``) split a loop over UAVs between threads. On a machine
whose cores are shared that can lose: a parallel region ends only when its slowest thread does, and a
thread descheduled by another process holds it up for a scheduler time slice (ms), so ten regions a
step can cost more than the step. Four choices here keep that from happening (measured in
benchmarks/threads.py, see benchmarks/README.md):

- **Thread count** = the cores this process may really use: its CPU affinity
  (``os.sched_getaffinity``) capped by a cgroup CPU quota (``cpu.max`` on cgroup v2,
  ``cpu.cfs_quota_us`` / ``cpu.cfs_period_us`` on v1), rounded down, at least 1. ``os.cpu_count()``
  counts the host's cores, which a container or ``taskset`` may not have. Overridden by
  ``SWARMGUARD_THREADS`` (read at import) and by :func:`set_threads` (the CLI's ``--threads``).
- **Threading layer**: TBB when its library loads (work stealing: the master thread takes the
  chunks of a worker that is not running, and an idle worker sleeps instead of spinning), else
  OpenMP with a passive wait policy (``OMP_WAIT_POLICY=PASSIVE``, ``KMP_BLOCKTIME=0``: a waiting
  thread sleeps instead of spinning on a core another process needs), else Numba's workqueue:
  Numba's own default order, once TBB's runtime is loadable (:func:`_load_tbb`). A layer or
  policy the user chose (``NUMBA_THREADING_LAYER``, ``OMP_WAIT_POLICY``) is kept.
- **Parallel threshold by work**: a kernel runs its parallel build when its work, N times its cost
  per UAV (about the neighbours each UAV visits), reaches :data:`PARALLEL_MIN_WORK`, not at a fixed N.
  And on top, :class:`Tuner` (used by ``simulate.step``) times steps with the parallel builds on and
  off, now and then, per size, and keeps the faster: on a busy machine that is often serial.

Everything here must run before Numba starts its threads (the first parallel kernel call); the
package imports this module first.
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "PARALLEL_MIN_WORK",
    "ThreadSettings",
    "Tuner",
    "get_threads",
    "set_threads",
    "settings",
    "usable_cpus",
]

ENV = "SWARMGUARD_THREADS"
#: the message for a bad ``SWARMGUARD_THREADS`` (the default count is used instead), else None
ENV_ERROR: str | None = None
#: a kernel goes parallel from this much work (UAVs x cost per UAV; see ``_jit.kernel``): about
#: 2,000 UAVs of a rule kernel with k = 12 neighbours, close to the fixed 2,048 UAVs of before
#: (chosen then from idle measurements, not re-measured per kernel)
PARALLEL_MIN_WORK = 24_000


def _cgroup_quota(root: Path = Path("/sys/fs/cgroup")) -> float | None:
    """CPUs allowed by the cgroup CPU quota (v2 ``cpu.max``, v1 ``cpu.cfs_*``), None if unlimited.

    Only the root of the mounted hierarchy is read: inside a container that is the container's own
    cgroup, which is where a quota is set."""
    try:
        quota, period = (root / "cpu.max").read_text().split()[:2]
        return None if quota == "max" else int(quota) / int(period)
    except (OSError, ValueError):
        pass
    try:
        q = int((root / "cpu" / "cpu.cfs_quota_us").read_text())
        p = int((root / "cpu" / "cpu.cfs_period_us").read_text())
        return None if q <= 0 or p <= 0 else q / p
    except (OSError, ValueError):
        return None


def usable_cpus(root: Path = Path("/sys/fs/cgroup")) -> int:
    """Cores this process may run on: affinity set, capped by the cgroup quota (floor), >= 1."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    quota = _cgroup_quota(root)
    if quota is not None:
        n = min(n, max(1, math.floor(quota)))
    return max(1, n)


def _env_threads() -> int | None:
    """``SWARMGUARD_THREADS`` as a positive int, None if unset; a bad value raises naming it."""
    text = os.environ.get(ENV, "").strip()
    if not text:
        return None
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1:
        raise ValueError(f"{ENV}: expected an integer >= 1, got {text!r}")
    return v


def _load_tbb() -> bool:
    """Make TBB's runtime loadable by Numba: the ``tbb`` wheel puts ``libtbb.so.12`` in
    ``<prefix>/lib``, which is not on the loader's path; loaded once by full path, the soname
    is then found by Numba's own ``dlopen``. False when there is no usable TBB."""
    if sys.platform != "linux":
        return False
    for lib in (Path(sys.prefix) / "lib", Path(sys.base_prefix) / "lib"):
        path = lib / "libtbb.so.12"
        if path.exists():
            try:
                ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
                return True
            except OSError:
                return False
    try:  # a system TBB (e.g. Debian's libtbb12)
        ctypes.CDLL("libtbb.so.12", mode=ctypes.RTLD_GLOBAL)
        return True
    except OSError:
        return False


def _configure() -> int:
    """The default thread count; sets the environment for Numba and OpenMP (only what the user
    left unset) and makes TBB loadable."""
    global ENV_ERROR
    usable = usable_cpus()
    try:
        wanted = _env_threads()
    except ValueError as exc:  # not at import: the CLI reports it (exit 2), set_threads raises it
        ENV_ERROR, wanted = str(exc), None
    default = wanted if wanted is not None else usable
    # Numba's pool: its size is the most set_threads can ask for later (read when Numba loads)
    os.environ.setdefault("NUMBA_NUM_THREADS", str(default))
    # read by OpenMP when Numba first loads it (the first parallel call), if that layer is used
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    os.environ.setdefault("KMP_BLOCKTIME", "0")
    # Numba's own order, when the user chose none, is TBB, then OpenMP, then workqueue: making
    # TBB loadable is all it takes (the layer is not written into the environment, where child
    # processes without swarmguard's loader would inherit a layer they cannot load)
    if os.environ.get("NUMBA_THREADING_LAYER", "default") in (
        "default",
        "tbb",
        "safe",
        "threadsafe",
    ):
        global TBB_LOADED
        TBB_LOADED = _load_tbb()
    return default


#: whether TBB's runtime was found and loaded (Numba then picks the TBB layer by default)
TBB_LOADED = False
_DEFAULT = _configure()

import numba  # noqa: E402  (after the environment is set)

#: Numba's pool (NUMBA_NUM_THREADS as Numba read it: ours, or the user's, or Numba's own default
#: when Numba was imported before swarmguard)
_POOL = int(numba.config.NUMBA_NUM_THREADS)


@dataclass
class _State:
    threads: int
    #: kernels may use their parallel builds (threads > 1 and the tuner's choice)
    parallel: bool = True
    min_work: int = PARALLEL_MIN_WORK
    tune: bool = True


STATE = _State(threads=min(_DEFAULT, _POOL))
STATE.parallel = STATE.threads > 1
if STATE.threads < _POOL:  # a pool larger than we want (Numba imported first, or set by hand)
    numba.set_num_threads(STATE.threads)


def _apply(n: int) -> None:
    numba.set_num_threads(n)
    STATE.threads = n
    STATE.parallel = n > 1


def set_threads(n: int | None = None, *, tune: bool | None = None) -> int:
    """Set the kernels' thread count (None: back to the default, the usable cores or
    ``SWARMGUARD_THREADS``); 1 runs every kernel serial. ``tune`` turns the step's
    serial/parallel tuner on or off. Returns the count now in force.

    Numba's thread count is per calling thread: call this from the thread that steps. The rest
    (the count the dispatch and the tuner see, the tuner's choices) is one per process, so
    several Python threads stepping at once should all use the same count.
    """
    if n is None:
        if ENV_ERROR is not None:
            raise ValueError(ENV_ERROR)
        n = min(_DEFAULT, _POOL)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"threads: expected an integer >= 1, got {n!r}")
    if n > _POOL:
        raise ValueError(
            f"threads: expected at most {_POOL} (the thread pool: usable cores, or set "
            f"NUMBA_NUM_THREADS / {ENV} before swarmguard is imported), got {n}"
        )
    if tune is not None:
        STATE.tune = bool(tune)
    _apply(n)
    return n


def get_threads() -> int:
    """The kernels' thread count now."""
    return STATE.threads


@dataclass(frozen=True)
class ThreadSettings:
    """What the kernels run with (benchmarks record it beside their timings)."""

    threads: int
    pool: int
    usable_cpus: int
    cgroup_quota: float | None
    layer: str
    layer_loaded: str | None
    tbb_loaded: bool
    omp_wait_policy: str | None
    kmp_blocktime: str | None
    parallel_min_work: int
    tune: bool

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def settings() -> ThreadSettings:
    """The current thread settings; ``layer_loaded`` is None until a parallel kernel has run."""
    try:
        loaded = str(numba.threading_layer())
    except ValueError:
        loaded = None
    return ThreadSettings(
        threads=STATE.threads, pool=_POOL, usable_cpus=usable_cpus(), cgroup_quota=_cgroup_quota(),
        layer=str(numba.config.THREADING_LAYER), layer_loaded=loaded, tbb_loaded=TBB_LOADED,
        omp_wait_policy=os.environ.get("OMP_WAIT_POLICY"),
        kmp_blocktime=os.environ.get("KMP_BLOCKTIME"), parallel_min_work=STATE.min_work,
        tune=STATE.tune,
    )  # fmt: skip


class Tuner:
    """Chooses, per swarm size, whether the step's kernels may go parallel, from timed steps.

    Each size class (the work N x (k + 4) rounded to a power of two) starts with a trial:
    ``trial`` steps with the parallel builds allowed and ``trial`` without, alternating so a
    change of load hits both. The
    faster median wins (parallel must win by ``margin``: ties go to one thread, which leaves the
    other core to whoever needs it) and is kept for ``period`` steps, then a new trial, since the
    load changes. Steps below the work threshold or on one thread are not timed at all. A trial
    costs at most ``trial`` steps at the slower setting per ``period``.
    """

    def __init__(self, trial: int = 6, period: int = 400, margin: float = 0.03):
        self.trial, self.period, self.margin = trial, period, margin
        self._cls: dict[tuple[int, int], list] = {}

    def begin(self, work: int) -> tuple | None:
        """Before a step of ``work`` (N x neighbours): sets ``STATE.parallel``; returns a token
        for :meth:`end` (None: nothing to time)."""
        if STATE.threads <= 1 or work < STATE.min_work:
            STATE.parallel = STATE.threads > 1
            return None
        if not STATE.tune:
            STATE.parallel = True
            return None
        key = (STATE.threads, max(int(work), 1).bit_length())
        c = self._cls.get(key)
        if c is None:  # [steps left of the choice, choice, serial times, parallel times]
            c = self._cls[key] = [0, True, [], []]
        if c[0] > 0:
            c[0] -= 1
            STATE.parallel = c[1]
            return None
        par = len(c[3]) <= len(c[2])  # alternate, parallel first
        STATE.parallel = par
        return key, par

    def end(self, token: tuple | None, seconds: float) -> None:
        """After the step: record its wall time; close a trial once both sides have enough."""
        if token is None:
            return
        key, par = token
        c = self._cls[key]
        c[3 if par else 2].append(seconds)
        if len(c[2]) >= self.trial and len(c[3]) >= self.trial:
            ts, tp = sorted(c[2])[len(c[2]) // 2], sorted(c[3])[len(c[3]) // 2]
            c[1] = tp < ts * (1.0 - self.margin)
            c[0] = self.period
            c[2], c[3] = [], []

    def choices(self) -> dict[tuple[int, int], bool]:
        """Current choice per (threads, size class): True = parallel."""
        return {k: v[1] for k, v in self._cls.items()}


#: the step's tuner (one per process; per thread count and size class)
TUNER = Tuner()
