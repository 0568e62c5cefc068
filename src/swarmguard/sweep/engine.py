"""The engine: run many independent cases on Dask, or in a plain loop, losing none.

Where the cases run (``scheduler``):

- ``None``: a Dask ``LocalCluster`` started here, of ``workers`` (default: one per usable core,
  :func:`swarmguard.threads.usable_cpus`) one-thread workers: worker processes for two or more,
  and for one worker a worker thread of this process (see "One local worker" below);
- ``"tcp://HOST:PORT"``: an existing Dask distributed cluster (``dask scheduler`` and
  ``dask worker`` started by the user), reached by its scheduler's address;
- ``"serial"``: a plain loop in this process (no Dask at all): the oracle the tests compare the
  clusters against, and the cheapest choice for a handful of cases.

Every worker runs the compiled kernels on one thread (``numba.set_num_threads(1)`` and
``swarmguard.set_threads(1)`` before each case, and ``NUMBA_NUM_THREADS=1`` in the local cluster's
worker processes' environment): several workers each spawning a thread per core would
oversubscribe the machine.

**One local worker** (``workers=1``, or a machine with one usable core) runs in this process:
``LocalCluster(processes=False)``, Dask's in-process transport, the worker's one thread beside the
client's. A second interpreter would spawn, import Dask and swarmguard and load the kernels again
(about 1.2 s of a 1,000-case study of 19 s, all of it on the critical path), and its batches and
results would be pickled between the processes. Nothing is lost by it: a worker process gave no
isolation between cases that a worker thread lacks (one process ran every case of its worker in
turn, with the same per-process caches), and a worker that dies takes this process with it
either way, which the journals survive (a restart skips what they hold). What the worker process
had from its environment, the thread gets per case: Numba's count for its thread, and
swarmguard's count (whether a kernel takes its parallel build), which is this process's; closing
the cluster gives this process back the count it had (:meth:`LocalStart.close`). And since
closing a cluster cannot stop a thread, a batch still running when its client stops (Ctrl-C, an
error) runs no further case (:data:`_STOPPED`): nothing is written into a store whose lock is
released. Two workers or more are processes, as before.

Cases travel in **batches**: one Dask task runs several cases in turn (:func:`run_batch`), as many
as make about :data:`TASK_SECONDS` of work (:data:`IN_PROCESS_TASK_SECONDS` for the one
in-process worker) at the median cost per case measured so far, fewer as the study ends, one
per task for long cases (:func:`batch_size`). Dask's own cost per task (scheduling, the worker's
bookkeeping, a message each way: 1.4-2 ms) is then paid once per batch, not once per 17 ms case.
Tasks are handed out as results come back, :data:`AHEAD` per worker thread, so each worker always
has its next task queued.

A case function takes the case's payload and returns a dict of scalars (what a store writes) or
any picklable value (what :func:`map_cases` hands back, e.g. an experiment's record). It runs inside
:func:`call_case`, which catches what it raises, so a failing case becomes a record with its
error and the others go on, the rest of its batch included. With a **sink** (a study's store) the
worker itself writes each case there the moment it finishes, when it reaches the store's folder
(always on the local cluster; on a cluster, when the workers share the filesystem), so a case is
durable at once although its result comes back with its batch; this process folds the batch into
the store's Parquet file when the batch's results arrive, off the worker's path. Workers that do
not reach it get one case per task and this process writes each case as it arrives. A worker that
dies during a batch makes Dask run the batch again elsewhere; the new attempt takes back from the
sink what the dead one finished (neither computed nor written twice) and runs the rest. A batch that kills
workers repeatedly ends as ``KilledWorker``: what it finished is kept, the rest is recorded as
failed.
"""

from __future__ import annotations

import math
import os
import pickle
import threading
import time
import traceback
from collections.abc import Callable, Iterable
from typing import Any

__all__ = [
    "SERIAL",
    "CaseFailed",
    "LocalStart",
    "SchedulerError",
    "batch_size",
    "call_case",
    "check_scheduler",
    "map_cases",
    "map_values",
    "run_batch",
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
    """Compiled kernels on one thread in this worker: Numba's count for the calling thread, and
    swarmguard's (which decides whether a kernel takes its parallel build, and whether the step's
    tuner times anything). A no-op where both are 1 already (a local worker process, whose pool
    is 1); in a worker inside the client's process (:func:`_start_local`) it changes the
    process's count, which :meth:`LocalStart.close` gives back."""
    from .. import threads

    try:
        import numba

        if numba.get_num_threads() != 1:
            numba.set_num_threads(1)
    except (ImportError, ValueError):  # pragma: no cover - numba is a dependency
        pass
    if threads.get_threads() != 1:
        threads.set_threads(1)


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
    # and the servers' health checks less often: the event loop's tick (every 20 ms), the system
    # monitor (500 ms) and the memory monitor (100 ms) each wake a thread that takes the GIL
    # from the case running beside it (about 0.8 ms of a worker's CPU per 17 ms case)
    config = {
        "distributed.scheduler.worker-saturation": float("inf"),
        "distributed.worker.profile.enabled": False,
        "distributed.admin.tick.interval": "1s",
        "distributed.admin.system-monitor.interval": "5s",
        "distributed.worker.memory.monitor-interval": "1s",
    }
    with dask.config.set(config):
        return _start_local(workers, LocalCluster, logging)


def _start_local(workers: int, LocalCluster, logging):
    # no dashboard; the scheduler's HTTP routes on a free port, not on 8787 (which another
    # cluster on the machine may hold: that would be a warning and a port taken at random)
    common = {
        "n_workers": workers, "threads_per_worker": 1, "dashboard_address": None,
        "scheduler_kwargs": {"dashboard_address": "127.0.0.1:0"},
        "silence_logs": logging.CRITICAL,  # a worker closing with its cluster logs noise
    }  # fmt: skip
    if workers == 1:
        # one worker: a thread of this process (Dask's in-process transport), not a second
        # interpreter that spawns, imports Dask and swarmguard and loads the kernels again
        # (about 1.2 s of a 1,000-case study's 19 s, on its critical path); see the module doc
        return LocalCluster(processes=False, **common)
    return LocalCluster(
        processes=True, host="127.0.0.1", **common,
        env={"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
             "MKL_NUM_THREADS": "1"},
    )  # fmt: skip


class LocalStart:
    """A local cluster of ``workers`` one-thread workers (processes; one worker: a thread of this
    process, see the module doc), starting in a background thread from the moment this is made:
    its start (importing Dask here, spawning the worker processes, which import Dask and the case
    function's modules: about a second) overlaps what the caller does meanwhile (validating the
    study, opening the store). :meth:`get` waits for it (and raises what the
    start raised); :meth:`close` waits for it too and closes it (idempotent). Hand it to
    :func:`map_cases` (``cluster=``), which uses it in place of starting one and closes it."""

    def __init__(self, workers: int | None = None) -> None:
        from ..threads import get_threads, usable_cpus

        self.workers = max(1, int(workers or usable_cpus()))
        #: the one worker runs in this process (see the module doc)
        self.in_process = self.workers == 1
        # what this process's kernels ran on before its in-process worker set one thread
        self._threads = get_threads()
        self._box: dict[str, Any] = {}
        self._thread = threading.Thread(
            target=self._start, name="swarmguard-cluster-start", daemon=True
        )
        self._thread.start()

    def _start(self) -> None:
        try:
            self._box["cluster"] = _local_cluster(self.workers)
        except BaseException as exc:  # handed to whoever waits for the cluster
            self._box["error"] = exc

    def get(self):
        """The started ``LocalCluster`` (waits for its start)."""
        self._thread.join()
        if "error" in self._box:
            raise self._box["error"]
        return self._box["cluster"]

    def close(self) -> None:
        self._thread.join()
        cluster = self._box.pop("cluster", None)
        if cluster is None:
            return
        # at the end of a study every result is in and stored; after an error or Ctrl-C the
        # finished cases are in the journals and a case still running is lost either way: the
        # workers need no graceful exit
        try:
            cluster.sync(_stop_workers, cluster, STOP_S)
        except Exception:  # pragma: no cover - the ordinary close below still runs
            pass
        cluster.close()
        if self.in_process:
            self._give_back_threads()

    def _give_back_threads(self) -> None:
        """This process's kernel thread count as before its in-process worker set one thread
        (Numba's count is per thread: the worker's thread alone had it set)."""
        from ..threads import STATE, set_threads

        if STATE.threads != self._threads:
            set_threads(self._threads)


#: how long a local worker gets to exit once the engine is done with it [s]; then its nanny kills
#: it. A worker's graceful exit is mostly its interpreter tearing down numba, pyarrow and Dask
#: (0.3-0.5 s of a 1,000-case study's 17 s); what the worker had to keep is in the store already
STOP_S = 0.1


async def _stop_workers(cluster, timeout: float) -> None:
    import asyncio

    await asyncio.gather(*(w.close(timeout=timeout) for w in list(cluster.workers.values())))


#: the work a Dask task aims at [s]: short cases go several to a task, so Dask's own cost per task
#: (scheduling, bookkeeping, one message each way, ~1 ms) is paid once for many cases
TASK_SECONDS = 0.5
#: the same for the one worker that runs in this process (``workers=1``): every task boundary
#: there costs the case thread a Dask round trip and this process a batch's Parquet file, both
#: on the one interpreter lock the cases hold; and the reason tasks stay short elsewhere (a worker
#: process killed mid-task takes its batch's unfinished cases with it) cannot arise, since the
#: worker cannot die without the sweep (a restart resumes from the journals)
IN_PROCESS_TASK_SECONDS = 2.0
#: the most cases in one task
MAX_BATCH = 256
#: tasks handed to the cluster ahead of the results, per worker thread: one running, one queued
#: on the worker, so no worker idles for a round trip between two tasks
AHEAD = 2
#: a sink (the store) that the workers cannot reach: the client writes this many cases between two
#: Parquet files
CLIENT_PART = 64
#: how often the client asks the cluster how many worker threads it has [s]
RECOUNT_S = 5.0

#: whether this process has run a case yet (its first case pays for loading the kernels)
_WARM = {"done": False}
#: the runs (:func:`map_cases` tokens) whose client has stopped: a batch of theirs still running
#: in this process (an in-process worker's thread, which closing the cluster cannot stop) runs
#: no further case, so that nothing is written to the store after its lock is released
_STOPPED: set[str] = set()


def task_seconds(start: LocalStart | None) -> float:
    """The work a task aims at on ``start``'s cluster [s]: :data:`IN_PROCESS_TASK_SECONDS` for
    the one worker in this process, else (worker processes, a cluster elsewhere)
    :data:`TASK_SECONDS`."""
    return IN_PROCESS_TASK_SECONDS if start is not None and start.in_process else TASK_SECONDS


def batch_size(costs: list[float], remaining: int, slots: int, target: float = TASK_SECONDS) -> int:
    """How many cases the next task gets: ``target`` seconds of work at the median measured cost
    per case (``costs``, [s], each process's first case left out), but at most
    ``remaining / (2 slots)`` so that tasks shrink as the study ends and no worker is left with a
    long last task while the others idle (guided self-scheduling); 1 before any cost is known."""
    if not costs or remaining <= 0:
        return 1
    recent = sorted(costs[-64:])
    per = max(recent[len(recent) // 2], 1e-6)
    size = int(target / per)
    guided = remaining // (2 * max(1, slots))
    return max(1, min(size, guided, MAX_BATCH))


def run_batch(
    fn: Callable[[Any], Any],
    batch: list[tuple[str, Any]],
    batch_id: str,
    sink: Any = None,
    one_thread: bool = True,
    each: Callable[[str, dict], None] | None = None,
    close: bool = True,
) -> dict[str, dict]:
    """Run the cases of one task in turn (on a worker): key -> :func:`call_case`'s dict, with
    ``"stored"`` (whether ``sink`` wrote it here) and ``"first"`` (the process's first case).

    With a ``sink`` that this process reaches (``sink.reachable()``), each case is handed to
    ``sink.add`` the moment it finishes (durable at once) and, with ``close``, the batch is closed
    with ``sink.close`` at the end (on a cluster the client closes it when the batch's results
    arrive, off the worker's path: see :func:`map_cases`). A task that Dask runs again (its
    worker died) first takes back from ``sink.recover`` the cases its earlier attempt finished:
    they are neither computed nor written twice. ``each(key, result)`` is called after each case
    (the plain loop's progress).
    """
    stored = sink is not None and sink.reachable()
    done = sink.recover(batch_id) if stored else {}
    out: dict[str, dict] = {}
    run = batch_id.rsplit("-", 1)[0]
    for key, payload in batch:
        if run in _STOPPED:
            return out  # nobody waits for the rest (see _STOPPED)
        if key in done:
            res = done[key]
        else:
            first = not _WARM["done"]
            res = call_case(fn, payload, one_thread)
            _WARM["done"] = True
            res["first"] = first
            if stored:
                sink.add(batch_id, key, payload, res)
        res["stored"] = stored
        out[key] = res
        if each is not None:
            each(key, res)
    if stored and close:
        sink.close(batch_id)
    return out


def _pack(data: Any) -> bytes:
    """A batch (or its results) as one pickle. Dask walks a task's arguments object by object,
    looking for futures and dependencies, and measures a result's size the same way (``sizeof``,
    sampling every dict): a batch of resolved scenarios is tens of thousands of dicts and lists,
    and walking them cost about 1 ms per case in the client and 0.9 ms in the worker's event
    loop. Bytes it passes as one object."""
    try:
        return pickle.dumps(data, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, AttributeError, TypeError):  # e.g. a payload's local function
        import cloudpickle

        return cloudpickle.dumps(data, protocol=pickle.HIGHEST_PROTOCOL)


def run_packed(fn: Callable[[Any], Any], blob: bytes, batch_id: str, sink: Any = None,
               close: bool = True) -> bytes:  # fmt: skip
    """:func:`run_batch` of a batch packed by the client, its results packed too (one pickle
    each way: see :func:`_pack`)."""
    return _pack(run_batch(fn, pickle.loads(blob), batch_id, sink, close=close))


def _failed(error: str) -> dict:
    return {
        "status": "error", "error": error, "value": None, "metrics": {},
        "wall_time_s": float("nan"), "worker": "", "numba_threads": 0, "stored": False,
        "first": False,
    }  # fmt: skip


def map_cases(
    fn: Callable[[Any], Any],
    items: Iterable[tuple[str, Any]],
    on_result: Callable[[str, dict], None] | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    sink: Any = None,
    batch: int | None = None,
    cluster: LocalStart | None = None,
) -> dict[str, dict]:
    """Run ``fn`` on every ``(key, payload)`` of ``items`` (keys unique) and return key -> result
    (:func:`call_case`'s dict), calling ``on_result(key, result)`` for each finished case.

    ``scheduler`` and ``workers``: see the module doc (``workers`` counts local-cluster workers;
    ignored with an address or ``"serial"``). ``cluster``: with ``scheduler`` None, a local cluster
    already starting (:class:`LocalStart`) to run on instead of starting one; it is closed at the
    end either way. ``fn`` must be importable by the workers (a
    module-level function, or a ``functools.partial`` of one).

    Cases go to the cluster in tasks of several cases (:func:`batch_size`, sized from the measured
    cost per case; ``batch`` fixes the size instead). ``sink`` (picklable; the store's
    :class:`~swarmguard.sweep.store.Sink`) is where the results must be durable: the workers write
    each case to it as it finishes (:func:`run_batch`) when they reach it, and the results come
    back per task. Workers that do not reach it (a cluster on other machines) get one case per
    task, and this process writes each case as its result arrives. Without a sink, results come
    back per task (``on_result`` is called as each task's cases arrive).
    """
    import secrets

    items = list(items)
    keys = [k for k, _ in items]
    if len(set(keys)) < len(keys):
        raise ValueError("map_cases: expected unique keys")
    if batch is not None and batch < 1:
        raise ValueError(f"map_cases: batch {batch!r}: expected a size >= 1 or None")
    if scheduler is not None and scheduler != SERIAL:
        check_scheduler(scheduler)
    results: dict[str, dict] = {}
    costs: list[float] = []
    token = secrets.token_hex(4)
    payloads = dict(items)
    client_part = {"id": f"{token}-client-0", "count": 0, "n": 0}

    def done(key: str, res: dict) -> None:
        if not res.get("first") and res["status"] == "ok" and math.isfinite(res["wall_time_s"]):
            costs.append(res["wall_time_s"])
        if sink is not None and not res.get("stored"):
            # the workers did not reach the sink (or the task died): this process writes it
            sink.add(client_part["id"], key, payloads[key], res)
            client_part["count"] += 1
            if client_part["count"] >= CLIENT_PART:
                flush_client()
        results[key] = res
        if on_result is not None:
            on_result(key, res)

    def flush_client() -> None:
        if client_part["count"]:
            sink.close(client_part["id"])
            client_part["n"] += 1
            client_part["id"], client_part["count"] = f"{token}-client-{client_part['n']}", 0

    if not items:
        if cluster is not None:
            cluster.close()
        return results
    pending = list(reversed(items))  # popped from the end: study order

    def take(slots: int, target: float = TASK_SECONDS) -> list[tuple[str, Any]]:
        size = batch or batch_size(costs, len(pending), slots, target)
        return [pending.pop() for _ in range(min(size, len(pending)))]

    try:
        if scheduler == SERIAL:
            n = 0
            while pending:
                part = take(1)
                run_batch(fn, part, f"{token}-{n}", sink, False, done)
                n += 1
            return results
        _on_cluster(fn, scheduler, workers, sink, batch, token, take, pending, done, cluster)
    finally:
        if cluster is not None:
            cluster.close()
        if sink is not None:
            flush_client()
    return results


def _on_cluster(fn, scheduler, workers, sink, batch, token, take, pending, done, start) -> None:
    """The Dask side of :func:`map_cases`: tasks handed out as results come back."""
    from distributed import Client, as_completed

    cluster = None
    if scheduler is None:
        if start is None:
            start = LocalStart(workers)
        cluster = start.get()
    target_s = task_seconds(start)
    try:
        target = cluster if cluster is not None else scheduler
        with Client(target, timeout=CONNECT_TIMEOUT, set_as_default=False) as client:
            # a sink with no token is one the workers must not write to: one case a task
            reach = sink is None or bool(getattr(sink, "token", True))
            state = {"slots": 1, "counted": -RECOUNT_S, "n": 0, "reach": reach}
            inflight: dict[str, tuple[str, list]] = {}
            # results are fetched in the background as tasks finish, not one round trip each
            stream = as_completed([], loop=client.loop, with_results=True, raise_errors=False)

            def submit() -> None:
                now = time.monotonic()
                if now - state["counted"] >= RECOUNT_S:
                    state["slots"] = max(1, sum(client.nthreads().values()))
                    state["counted"] = now
                while pending and len(inflight) < AHEAD * state["slots"]:
                    part = take(state["slots"], target_s) if state["reach"] else [pending.pop()]
                    bid = f"{token}-{state['n']}"
                    state["n"] += 1
                    # the batch's Parquet file is written here, not on the worker (close=False):
                    # the worker goes straight on to its next batch while this process, idle
                    # otherwise, folds the journal (~5 ms; the first Parquet write of a process
                    # also pays ~0.3 s for pyarrow importing pandas)
                    future = client.submit(
                        run_packed, fn, _pack(part), bid, sink, key=f"swarmguard-batch-{bid}",
                        pure=False, close=False,
                    )  # fmt: skip
                    inflight[future.key] = (bid, part)
                    stream.add(future)

            submit()
            for future, out in stream:
                bid, part = inflight.pop(future.key)
                if future.status == "finished":
                    got = pickle.loads(out)
                    if sink is not None and not all(r["stored"] for r in got.values()):
                        state["reach"] = False  # the workers do not see the store: 1 case a task
                    if sink is not None and any(r["stored"] for r in got.values()):
                        sink.close(bid)  # the worker journalled its cases: into one Parquet file
                else:  # the task itself failed: its worker died too often (KilledWorker)
                    got = dict(sink.recover(bid)) if sink is not None else {}
                    if got:
                        sink.close(bid)  # what the dead attempts finished, into the store
                    for r in got.values():
                        r["stored"] = True
                    for key, _ in part:
                        got.setdefault(key, _failed(f"{type(out).__name__}: {out}"))
                future.release()
                for key, _ in part:
                    done(key, got[key])
                submit()
    finally:
        _STOPPED.add(token)  # an interrupted run's batch in this process stops between cases
        if start is not None:
            start.close()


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
