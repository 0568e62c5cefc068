"""The sweep engine's cost: cases per second, overhead against a plain loop, speed-up with 2 workers.

Run from the repository root::

    .venv/bin/python benchmarks/sweep.py                       # 1,000 cases of 2 s flights, 3 rounds
    .venv/bin/python benchmarks/sweep.py --cases 200 --repeats 1 --json results/sweep.json

The study is ``single-swarm`` (12 UAVs) flown for ``--duration`` seconds under ``--cases`` seeds,
measured with ``"summary"``. Each round times, in this order (``--runs`` picks some):

- ``loop``: the plain loop in this process, the results kept, no Dask, no store (this process
  imported swarmguard and loaded the kernels before the timer);
- ``engine-1``: :func:`swarmguard.sweep.run_study` into a fresh store on a fresh local cluster of
  one worker (cluster start, Parquet writes, close; the one worker is a thread of this process,
  whose kernels are loaded already; before that, a worker process importing and loading them);
- ``running-1``: ``run_study`` on a local cluster of one worker started and warmed before the
  timer (``scheduler=`` its address, as a notebook keeps one cluster for many studies): what the
  engine costs per case, without its fixed start-up;
- ``engine-2`` and ``running-2``: the same with two workers (two processes);
- ``loop-2``: the reference for two workers: two plain loops in two processes (started, kernels
  loaded, then timed from a common start), each over half the cases: what two cores give any
  engine at that moment on a machine shared with other work;
- ``plain-proc`` and ``sweep-proc``: whole processes on the same study file: this script's
  ``--plain`` (import, validate, load the kernels on one thread, run every case keeping its
  results, write them as one Parquet file) and ``swarmguard sweep --workers 1``. Each pays its
  own interpreter, imports, validation, kernel load, writes and exit: the fair pair for a fresh
  cluster (``loop`` against ``engine-1`` counts the worker's imports and kernel load for the
  engine but not the loop's own).

It prints a Markdown report (machine, load, medians over the rounds, wall and CPU time, the
median per-round ratio of each pair; the CPU seconds of the processes and their workers measure
what the engine itself costs even on a busy machine, where wall time also measures the others'
work; each round's load average and the share of a core the loop got) and PASS/FAIL checks
against the targets: the engine's overhead with one worker under 10 % of the plain loop in wall
time (on ``sweep-proc / plain-proc`` when measured, else ``engine-1 / loop``), and a speed-up of
at least 1.7x from one worker to two (``engine-1 / engine-2``). On a machine shared with other
work both can fail without a regression. Exit status: 0 when no check fails, 1 when a target
fails (``TARGET FAILED: ...`` on stderr, see targets.py), 2 on bad options.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

from targets import check_line, exit_status  # benchmarks/ is the script's folder

T_OVERHEAD = 0.10  # the engine (one worker) within 10 % of the plain loop
T_SPEEDUP = 1.7  # two workers at least 1.7x one worker


def _study(cases: int, duration: float):
    from swarmguard.sweep import study_from_dict

    raw = {
        "name": "bench", "scenario": "single-swarm", "seeds": cases, "measure": "summary",
        "set": {"simulation.duration": duration},
    }  # fmt: skip
    return study_from_dict(raw, source="benchmark")


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (the local cluster's workers,
    once the cluster has closed and reaped them)."""
    me, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _loop(study) -> tuple[float, float]:
    from swarmguard.sweep import run_case

    c0, t0 = _cpu(), time.perf_counter()
    results = [run_case(c.payload) for c in study.cases]  # kept, as the engine keeps them
    elapsed = time.perf_counter() - t0
    if len(results) != len(study):
        raise SystemExit("loop: a case is missing")
    return elapsed, _cpu() - c0


def _process(argv: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of a whole process (``argv``) and every process it started and
    reaped (the CLI's cluster workers), from its start to its exit."""
    import subprocess

    def children() -> float:
        kids = resource.getrusage(resource.RUSAGE_CHILDREN)
        return kids.ru_utime + kids.ru_stime

    c0, t0 = children(), time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"{argv[:3]}...: exit {done.returncode}: {done.stderr[-400:]}")
    return elapsed, children() - c0


def _plain_process(study_file: Path, folder: Path) -> tuple[float, float]:
    return _process([sys.executable, __file__, "--plain", str(study_file), str(folder / "plain")])


def _sweep_process(study_file: Path, folder: Path) -> tuple[float, float]:
    cli = Path(sys.executable).with_name("swarmguard")
    return _process([str(cli), "sweep", str(study_file), "--out", str(folder / "sweep-cli"),
                     "--workers", "1", "--overwrite", "--quiet"])  # fmt: skip


def _engine(study, workers: int, folder: Path) -> tuple[float, float]:
    from swarmguard.sweep import run_study

    c0, t0 = _cpu(), time.perf_counter()
    counts = run_study(study, folder / f"engine-{workers}", workers=workers, overwrite=True)
    elapsed = time.perf_counter() - t0
    if counts["failed"] or counts["computed"] != len(study):
        raise SystemExit(f"engine-{workers}: {counts}")
    return elapsed, _cpu() - c0


def plain(study_file: Path, out: Path) -> None:
    """``--plain STUDY OUT``: the plain loop as a whole process, the other side of
    ``swarmguard sweep STUDY --out OUT``: it pays the same interpreter start, imports and study
    validation, loads the kernels itself (on one thread, as the engine's workers), keeps every
    case's result, and writes them at the end as one Parquet file (where the engine writes a row
    per case as it finishes): the same cases, the same results, no engine."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    import swarmguard
    from swarmguard.sweep import load_study, run_case

    swarmguard.set_threads(1)
    study = load_study(study_file)
    rows = [{"case_id": c.id, **run_case(c.payload)} for c in study.cases]
    out.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows), out / "results.parquet")


def _half(cases: int, duration: float, half: int) -> None:
    """A ``loop-2`` process: its half of the study, timed from the line on stdin."""
    from swarmguard.sweep import run_case

    study = _study(cases, duration)
    mine = study.cases[half::2]
    run_case(mine[0].payload)
    print("ready", flush=True)
    sys.stdin.readline()
    c0, t0 = time.process_time(), time.perf_counter()
    for c in mine:
        run_case(c.payload)
    print(f"{time.perf_counter() - t0} {time.process_time() - c0}", flush=True)


def _loop2(cases: int, duration: float) -> tuple[float, float]:
    import subprocess

    argv = [sys.executable, __file__, "--cases", str(cases), "--duration", str(duration)]
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}  # as the engine's workers
    procs = [
        subprocess.Popen([*argv, "--half", str(i)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True, env=env)
        for i in (0, 1)
    ]  # fmt: skip
    try:
        for p in procs:
            if p.stdout.readline().strip() != "ready":
                raise SystemExit("loop-2: a half did not start")
        t0 = time.perf_counter()
        for p in procs:
            p.stdin.write("go\n")
            p.stdin.flush()
        used = [float(p.stdout.readline().split()[1]) for p in procs]
        elapsed = time.perf_counter() - t0
    finally:
        for p in procs:
            p.wait()
    return elapsed, sum(used)


def _running(study, workers: int, folder: Path) -> tuple[float, float]:
    """run_study on a cluster started (and its kernels loaded) before the timer; CPU time of this
    process and of the worker processes (psutil: they are not reaped children yet)."""
    import psutil
    from distributed import Client

    from swarmguard.sweep import run_case, run_study
    from swarmguard.sweep.engine import _local_cluster

    cluster = _local_cluster(workers)
    try:
        with Client(cluster, set_as_default=False) as client:
            client.run(run_case, study.cases[0].payload)  # imports and kernels, on every worker
            # one worker is a thread of this process (already in _cpu): only worker processes
            pids = set(client.run(os.getpid).values()) - {os.getpid()}
            procs = [psutil.Process(pid) for pid in pids]

        def used() -> float:
            return _cpu() + sum(sum(p.cpu_times()[:2]) for p in procs)

        c0, t0 = used(), time.perf_counter()
        counts = run_study(
            study, folder / f"running-{workers}", scheduler=cluster.scheduler_address,
            overwrite=True,
        )  # fmt: skip
        elapsed, cpu = time.perf_counter() - t0, used() - c0
    finally:
        cluster.close()
    if counts["failed"] or counts["computed"] != len(study):
        raise SystemExit(f"running-{workers}: {counts}")
    return elapsed, cpu


def _nothing(x):
    return x


def _startup(study) -> dict[str, float]:
    """The fixed costs of a fresh one-worker local cluster, in wall time [s]: its start (its
    worker is a thread of this process: no spawn, no second import), the first case and a second
    one, Dask's cost per task (1,000 empty tasks handed out at once), and closing the cluster."""
    from distributed import Client

    from swarmguard.sweep import run_case
    from swarmguard.sweep.engine import _local_cluster

    out = {}
    t0 = time.perf_counter()
    cluster = _local_cluster(1)
    out["cluster start"] = time.perf_counter() - t0
    try:
        with Client(cluster, set_as_default=False) as client:
            for name, payload in (("first case", study.cases[0].payload),
                                  ("second case", study.cases[1].payload)):  # fmt: skip
                t0 = time.perf_counter()
                client.submit(run_case, payload, pure=False).result()
                out[name] = time.perf_counter() - t0
            t0 = time.perf_counter()
            client.gather(client.map(_nothing, range(1000), pure=False))
            out["empty task (1,000 at once, per task)"] = (time.perf_counter() - t0) / 1000
    finally:
        t0 = time.perf_counter()
        cluster.close()
        out["cluster close"] = time.perf_counter() - t0
    out.update(_store_costs(study))
    return out


def _store_costs(study) -> dict[str, float]:
    """The store's writes [s]: one journal line (a finished case), and closing a batch of 1 and
    of 30 rows (reading its journal back, one Parquet file, removing the journal), medians of
    50, in a scratch store."""
    from swarmguard.sweep import run_case
    from swarmguard.sweep.store import Sink

    res = {"status": "ok", "error": None, "wall_time_s": 0.02, "worker": "here:1",
           "numba_threads": 1, "metrics": run_case(study.cases[0].payload)}  # fmt: skip
    item = {"row": {"seed": 0, "case_id": "seed=0", "case_key": "0" * 16}}
    out = {}
    with tempfile.TemporaryDirectory(prefix="sweep-store-") as tmp:
        for label, rows in (("journal line", 1), ("closing a batch of 1 case", 1),
                            ("closing a batch of 30 cases", 30)):  # fmt: skip
            times = []
            for i in range(50):
                sink = Sink(tmp, "", "")
                for r in range(rows):
                    t0 = time.perf_counter()
                    sink.add(f"b{i}", f"{r:016d}", item, res)
                    lined = time.perf_counter() - t0
                t0 = time.perf_counter()
                sink.close(f"b{i}")
                times.append(lined if label == "journal line" else time.perf_counter() - t0)
            out[label] = statistics.median(times)
    return out


#: every run, in the order of a round: the pairs compared (loop / engine-1 / running-1, plain-proc /
#: sweep-proc) are next to each other, so a ratio within a round is taken at about the same load
RUNS = ("loop", "engine-1", "running-1", "engine-2", "running-2", "loop-2", "plain-proc",
        "sweep-proc")  # fmt: skip
#: (numerator, denominator) of the per-round ratios reported (medians over the rounds)
PAIRS = (("engine-1", "loop"), ("running-1", "loop"), ("sweep-proc", "plain-proc"),
         ("engine-1", "engine-2"), ("running-1", "running-2"), ("loop", "loop-2"))  # fmt: skip


def _ratios(times: dict[str, list[float]]) -> dict[str, float]:
    """Median over the rounds of each pair's ratio within a round (a over b)."""
    out = {}
    for a, b in PAIRS:
        if times.get(a) and times.get(b):
            out[f"{a} / {b}"] = statistics.median(
                x / y for x, y in zip(times[a], times[b], strict=True)
            )
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=1000, help="cases (seeds) in the study")
    p.add_argument("--duration", type=float, default=2.0, help="seconds flown per case")
    p.add_argument("--repeats", type=int, default=3, help="rounds (medians over them)")
    p.add_argument("--json", type=Path, help="also write the numbers here")
    p.add_argument("--half", type=int, choices=(0, 1), help=argparse.SUPPRESS)  # a loop-2 process
    p.add_argument(
        "--plain", nargs=2, type=Path, metavar=("STUDY", "OUT"),
        help="only run STUDY (a study file) in a plain loop, as a whole process, results into OUT "
        "(the reference for timing `swarmguard sweep STUDY --out OUT` from outside)",
    )  # fmt: skip
    p.add_argument(
        "--write-study", type=Path, metavar="FILE",
        help="only write the benchmark's study (--cases, --duration) as a study file",
    )  # fmt: skip
    p.add_argument(
        "--runs", default=",".join(RUNS),
        help=f"comma-separated runs of a round, in this order (default: all: {','.join(RUNS)})",
    )  # fmt: skip
    p.add_argument("--no-startup", action="store_true", help="skip the fixed-cost breakdown")
    args = p.parse_args(argv)
    runs = tuple(r for r in RUNS if r in args.runs.split(","))
    if set(args.runs.split(",")) - set(RUNS) or not runs:
        p.error(f"--runs {args.runs!r}: expected a comma-separated subset of {','.join(RUNS)}")
    if args.plain is not None:
        plain(*args.plain)
        return 0
    if args.write_study is not None:
        args.write_study.write_text(
            f'name = "bench"\nscenario = "single-swarm"\nseeds = {args.cases}\n'
            f'measure = "summary"\n\n[set]\n"simulation.duration" = {args.duration!r}\n'
        )
        return 0
    if args.cases < 2 or args.repeats < 1 or not args.duration > 0:
        p.error("expected --cases >= 2, --repeats >= 1, --duration > 0")
    if args.half is not None:
        _half(args.cases, args.duration, args.half)
        return 0
    from swarmguard import __version__
    from swarmguard.sweep import run_case
    from swarmguard.sweep.store import git_revision

    t0 = time.perf_counter()
    study = _study(args.cases, args.duration)
    build = time.perf_counter() - t0
    run_case(study.cases[0].payload)  # compile (or load) the kernels once before any timing
    load_before = os.getloadavg()
    times: dict[str, list[float]] = {k: [] for k in runs}
    cpu: dict[str, list[float]] = {k: [] for k in runs}
    loads: list[list[float]] = []
    fns = {
        "loop": lambda tmp: _loop(study),
        "engine-1": lambda tmp: _engine(study, 1, tmp),
        "engine-2": lambda tmp: _engine(study, 2, tmp),
        "running-1": lambda tmp: _running(study, 1, tmp),
        "running-2": lambda tmp: _running(study, 2, tmp),
        "loop-2": lambda tmp: _loop2(args.cases, args.duration),
        "plain-proc": lambda tmp: _plain_process(tmp / "study.toml", tmp),
        "sweep-proc": lambda tmp: _sweep_process(tmp / "study.toml", tmp),
    }
    with tempfile.TemporaryDirectory(prefix="sweep-bench-") as tmp:
        main([f"--cases={args.cases}", f"--duration={args.duration!r}",
              f"--write-study={Path(tmp) / 'study.toml'}"])  # fmt: skip
        for _ in range(args.repeats):
            loads.append([round(os.getloadavg()[0], 2)])
            for k in runs:
                wall, used = fns[k](Path(tmp))
                times[k].append(wall)
                cpu[k].append(used)
                loads[-1].append(round(os.getloadavg()[0], 2))
        startup = {} if args.no_startup else _startup(study)
    load_after = os.getloadavg()
    med = {k: statistics.median(v) for k, v in times.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
    ratios = _ratios(times)
    n = args.cases
    print(f"# sweep engine: {n} cases of {args.duration:g} s flights (single-swarm, 12 UAVs)\n")
    print(f"- machine: {platform.node()}, {os.cpu_count()} cores, {platform.processor() or '?'}, "
          f"Python {platform.python_version()}")  # fmt: skip
    print(f"- swarmguard {__version__}, git {git_revision()}")
    print(f"- load average (1, 5, 15 min): before {', '.join(f'{v:.1f}' for v in load_before)}; "
          f"after {', '.join(f'{v:.1f}' for v in load_after)}")  # fmt: skip
    print(
        f"- building the study (validating {n} scenarios): {build:.2f} s (in the runs only for "
        "plain-proc and sweep-proc, which build it themselves)"
    )
    print(f"- rounds: {args.repeats}; medians below; every round's times in the JSON\n")
    print(
        "| run | median wall time [s] | cases/s | per case [ms] | CPU time [s] | CPU per case [ms] |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for k, v in med.items():
        c = med_cpu[k]
        print(
            f"| {k} | {v:.2f} | {n / v:.1f} | {1000 * v / n:.1f} | {c:.2f} | {1000 * c / n:.1f} |"
        )
    print(f"\n| round | 1-min load before each run ({', '.join(runs)}), after "
          "| loop's share of a core (CPU / wall) |")  # fmt: skip
    print("|---:|---|---:|")
    ref = "loop" if "loop" in runs else runs[0]
    for i, (lo, t, c) in enumerate(zip(loads, times[ref], cpu[ref], strict=True)):
        print(f"| {i + 1} | {', '.join(f'{v:.1f}' for v in lo)} | {c / t:.0%} ({ref}) |")
    if ratios:
        print("\nWall-time ratios within a round (median over the rounds): "
              + ", ".join(f"{k} {v:.3f}" for k, v in ratios.items()))  # fmt: skip
    if startup:
        print("\nFixed costs of a fresh one-worker cluster (wall time, once, after the rounds): "
              + ", ".join(f"{k} {1000 * v:.{0 if v >= 0.01 else 2}f} ms"
                          for k, v in startup.items()))  # fmt: skip
    cpu_over = {f"{a} / {b}": med_cpu[a] / med_cpu[b] - 1 for a, b in PAIRS[:3]
                if a in med_cpu and b in med_cpu}  # fmt: skip
    if cpu_over:
        print("\nCPU overhead (CPU seconds of the processes and their workers; what the engine "
              "itself costs, whatever else the machine runs): "
              + ", ".join(f"{k} {v:+.1%}" for k, v in cpu_over.items()))  # fmt: skip
    # the overhead target on the fair pair: both whole processes (each pays its own interpreter,
    # imports, study validation and kernel load); in-process, the loop's process has all that
    # done before its timer while a fresh cluster's worker pays it inside the engine's time
    lines = []
    for key, what in (("sweep-proc / plain-proc", "whole processes: swarmguard sweep --workers 1 "
                       "against a plain-loop script"),
                      ("engine-1 / loop", "in this process, a fresh one-worker cluster against "
                       "the warm loop")):  # fmt: skip
        if key in ratios:
            over = ratios[key] - 1.0
            lines.append(check_line(f"engine overhead against the plain loop < {T_OVERHEAD:.0%} "
                                    f"({what}): {over:+.1%}", over < T_OVERHEAD))  # fmt: skip
            break
    else:
        lines.append(check_line(f"engine overhead against the plain loop < {T_OVERHEAD:.0%}",
                                None))  # fmt: skip
    if "engine-1 / engine-2" in ratios:
        sp = med["engine-1"] / med["engine-2"]
        lines.append(check_line(f"speed-up 1 -> 2 workers >= {T_SPEEDUP}x: {sp:.2f}x",
                                sp >= T_SPEEDUP))  # fmt: skip
    else:
        lines.append(check_line(f"speed-up 1 -> 2 workers >= {T_SPEEDUP}x", None))
    print()
    print("\n".join(lines))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({
            "cases": n, "duration_s": args.duration, "runs": runs, "times_s": times,
            "median_s": med, "cpu_s": cpu, "median_cpu_s": med_cpu, "loads_1min": loads,
            "ratios": ratios, "load_before": load_before, "load_after": load_after,
            "git": git_revision(), "startup_s": startup,
        }, indent=2) + "\n")  # fmt: skip
    return exit_status(lines)


if __name__ == "__main__":
    sys.exit(main())
