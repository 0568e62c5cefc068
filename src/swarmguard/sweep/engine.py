"""The engine: run many independent cases on Dask, or in a plain loop, losing none.

Where the cases run (``scheduler``):

- ``None``: an in-process Dask ``LocalCluster`` of ``workers`` processes (default: one per core),
  each with one thread;
- ``"tcp://HOST:PORT"``: an existing Dask distributed cluster (``dask scheduler`` and
  ``dask worker`` started by the user), reached by its scheduler's address;
- ``"serial"``: a plain loop in this process (no Dask at all): the oracle the tests compare the
  clusters against, and the cheapest choice for a handful of cases.

Every worker runs the compiled kernels on one thread (``numba.set_num_threads(1)`` before each
case, and ``NUMBA_NUM_THREADS=1`` in the local cluster's worker environment): several workers each
spawning a thread per core would oversubscribe the machine.

A case function takes the case's payload and returns a dict of scalars (what a store writes) or
any picklable value (what :func:`map_cases` hands back, e.g. an experiment's record). It runs inside
:func:`call_case`, which catches what it raises, so a failing case becomes a record with its
error and the others go on. A worker that dies during a case (killed, out of memory) makes Dask
run the case again elsewhere; a case that kills workers repeatedly ends as ``KilledWorker`` and is
recorded as failed. Results come back to this process, which hands each to ``on_result`` (the
store writes it at once) as it arrives: nothing is lost when this process is killed but the cases
in flight, and no case is written twice.
"""

from __future__ import annotations

import os
import time
import traceback
from collections.abc import Callable, Iterable
from typing import Any

__all__ = [
    "SERIAL",
    "CaseFailed",
    "SchedulerError",
    "call_case",
    "check_scheduler",
    "map_cases",
    "map_values",
]

#: the ``scheduler`` value for a plain loop in this process
SERIAL = "serial"
#: how long to wait for a cluster's scheduler to answer [s]
CONNECT_TIMEOUT = 10.0
_PROTOCOLS = ("tcp://", "tls://", "ucx://", "ws://", "wss://")


class CaseFailed(RuntimeError):
    """A case of :func:`map_values` raised (its message is the case's error)."""


class SchedulerError(ValueError):
    """A ``scheduler`` that is not an address, or a cluster that does not answer."""


def check_scheduler(scheduler: str | None, timeout: float = CONNECT_TIMEOUT) -> None:
    """Refuse (:class:`SchedulerError`) a ``scheduler`` that is neither None, ``"serial"`` nor
    ``PROTOCOL://HOST:PORT``, or a cluster that does not answer within ``timeout`` seconds."""
    if scheduler is None or scheduler == SERIAL:
        return
    rest = scheduler.split("://", 1)[-1]
    host, _, port = rest.rpartition(":")
    if not scheduler.startswith(_PROTOCOLS) or not host or not port.isdigit():
        raise SchedulerError(
            f"--scheduler {scheduler!r}: expected an address such as tcp://HOST:8786, or 'serial'"
        )
    from distributed import Client

    try:
        with Client(scheduler, timeout=timeout, set_as_default=False):
            pass
    except (OSError, TimeoutError) as exc:
        raise SchedulerError(
            f"--scheduler {scheduler}: no Dask scheduler answered within {timeout:g} s ({exc})"
        ) from None


def _one_thread() -> None:
    """Compiled kernels on one thread in this worker (no-op where numba's pool is already 1)."""
    try:
        import numba

        if numba.get_num_threads() != 1:
            numba.set_num_threads(1)
    except (ImportError, ValueError):  # pragma: no cover - numba is a dependency
        pass


def _threads() -> int:
    try:
        import numba

        return int(numba.get_num_threads())
    except ImportError:  # pragma: no cover - numba is a dependency
        return 0


def call_case(fn: Callable[[Any], Any], payload: Any, one_thread: bool = True) -> dict:
    """Run ``fn(payload)`` and return ``{"status": "ok", "value": what fn returned, "metrics":
    the same if it is a dict (a store's row), "wall_time_s", "worker", "numba_threads"}``, or
    ``{"status": "error", "error": "Type: message", ...}`` if it raised."""
    if one_thread:
        _one_thread()
    worker = f"{os.uname().nodename}:{os.getpid()}"
    threads = _threads()
    t0 = time.perf_counter()
    try:
        metrics = fn(payload)
    except Exception as exc:  # a failing case is data, not the end of the study
        last = traceback.extract_tb(exc.__traceback__)[-1:]
        where = f" at {last[0].filename}:{last[0].lineno}" if last else ""
        return {
            "status": "error", "error": f"{type(exc).__name__}: {exc}{where}", "value": None,
            "metrics": {},
            "wall_time_s": time.perf_counter() - t0, "worker": worker, "numba_threads": threads,
        }  # fmt: skip
    return {
        "status": "ok", "error": None, "value": metrics,
        "metrics": dict(metrics) if isinstance(metrics, dict) else {},
        "wall_time_s": time.perf_counter() - t0, "worker": worker, "numba_threads": threads,
    }  # fmt: skip


def _local_cluster(workers: int):
    import logging

    import dask
    from distributed import LocalCluster

    # every case is a root task: without this the scheduler hands a worker its next case only
    # when the last one is reported done, and the worker idles for that round trip each case
    # and no statistical profiler sampling each case's stack every 10 ms (it cost the workers
    # more CPU than the cases' bookkeeping)
    config = {
        "distributed.scheduler.worker-saturation": float("inf"),
        "distributed.worker.profile.enabled": False,
    }
    with dask.config.set(config):
        return _start_local(workers, LocalCluster, logging)


def _start_local(workers: int, LocalCluster, logging):
    return LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
        # no dashboard; the scheduler's HTTP routes on a free port, not on 8787 (which another
        # cluster on the machine may hold: that would be a warning and a port taken at random)
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}, host="127.0.0.1",
        silence_logs=logging.CRITICAL,  # a worker closing with its cluster logs noise
        env={"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
             "MKL_NUM_THREADS": "1"},
    )  # fmt: skip


def map_cases(
    fn: Callable[[Any], Any],
    items: Iterable[tuple[str, Any]],
    on_result: Callable[[str, dict], None] | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
) -> dict[str, dict]:
    """Run ``fn`` on every ``(key, payload)`` of ``items`` (keys unique) and return key -> result
    (:func:`call_case`'s dict), calling ``on_result(key, result)`` as each one finishes.

    ``scheduler`` and ``workers``: see the module doc (``workers`` counts local-cluster processes;
    ignored with an address or ``"serial"``). ``fn`` must be importable by the workers (a
    module-level function, or a ``functools.partial`` of one).
    """
    items = list(items)
    keys = [k for k, _ in items]
    if len(set(keys)) < len(keys):
        raise ValueError("map_cases: expected unique keys")
    if scheduler is not None and scheduler != SERIAL:
        check_scheduler(scheduler)
    results: dict[str, dict] = {}

    def done(key: str, res: dict) -> None:
        results[key] = res
        if on_result is not None:
            on_result(key, res)

    if not items:
        return results
    if scheduler == SERIAL:
        for key, payload in items:
            done(key, call_case(fn, payload, one_thread=False))
        return results

    from distributed import Client, as_completed

    cluster = None
    if scheduler is None:
        cluster = _local_cluster(max(1, int(workers or os.cpu_count() or 1)))
    try:
        target = cluster if cluster is not None else scheduler
        with Client(target, timeout=CONNECT_TIMEOUT, set_as_default=False) as client:
            futures = client.map(
                call_case, [fn] * len(items), [p for _, p in items],
                key=[f"swarmguard-case-{k}" for k in keys], pure=False,
            )  # fmt: skip
            by_future = {f.key: k for f, k in zip(futures, keys, strict=True)}
            # results are fetched in the background as cases finish, not one round trip each
            stream = as_completed(futures, loop=client.loop, with_results=True, raise_errors=False)
            for future, out in stream:
                key = by_future[future.key]
                if future.status == "finished":
                    res = out
                else:  # the task itself failed: its worker died too often (KilledWorker)
                    res = {
                        "status": "error", "error": f"{type(out).__name__}: {out}",
                        "value": None, "metrics": {}, "wall_time_s": float("nan"), "worker": "",
                        "numba_threads": 0,
                    }  # fmt: skip
                future.release()
                done(key, res)
    finally:
        if cluster is not None:
            cluster.close()
    return results


def map_values(
    fn: Callable[[Any], Any],
    payloads: list,
    scheduler: str | None = SERIAL,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list:
    """``[fn(p) for p in payloads]`` on the engine: in order, ``progress(done, total)`` after
    each, and :class:`CaseFailed` if any case raised (after all have run). The default is the
    plain loop; pass ``scheduler=None`` for a local cluster or an address for a cluster.

    This is how an experiment's own loop over cases goes onto the engine: its case function at
    module level, one picklable payload per case.
    """
    keys = [str(i) for i in range(len(payloads))]
    count = {"done": 0}

    def tick(key: str, res: dict) -> None:
        count["done"] += 1
        if progress is not None:
            progress(count["done"], len(keys))

    results = map_cases(fn, zip(keys, payloads, strict=True), tick, scheduler, workers)
    failed = [f"case {k}: {results[k]['error']}" for k in keys if results[k]["status"] != "ok"]
    if failed:
        raise CaseFailed("; ".join(failed))
    return [results[k]["value"] for k in keys]
