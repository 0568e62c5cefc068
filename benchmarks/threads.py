"""One thread against two, idle and beside a busy process, per Numba threading layer.

Run from the repository root::

    .venv/bin/python benchmarks/threads.py                       # tbb and omp, ~3 min
    .venv/bin/python benchmarks/threads.py --layers tbb,omp,workqueue --json results/threads.json

The workload is benchmarks/step.py's (one swarm at constant density, all five rules). For each
threading layer one fresh worker process measures every N twice: in an "idle" block (nothing
started beside it) and in a "busy" block, with one competing process spinning
(``python -c 'while 1: pass'``) for the whole block. Within a block each N's steps alternate
``set_threads(1)`` and ``set_threads(2)``, step by step, so a change of load hits both; the
medians are compared. The 2-thread setting runs as the package runs it: the step's tuner
(``threads.TUNER``) may pick the serial builds when they are faster (``--no-tune``: always the
parallel builds above the work threshold). The tuner's first trial at each size (``2 x trial``
steps at 2 threads, half of them serial) runs in the warm-up: timed, its serial steps would sit
among the 2-thread ones and pull their median toward the 1-thread time. The timed steps are the
setting it chose. The load average is recorded before each block.

The host probes (eighteenth session). On this VM the 2-thread step's speed-up at N = 100,000
moved from 1.3x to 2.0x from one second to the next with the same code (benchmarks/README.md,
"The host under the idle check"), with two host states that plain kernels show: (1) the two
vCPUs run at different speeds (a pure-Python loop pinned to one takes ~20-25 ms, on the other
~40-45 ms); 1 thread, which the kernel puts on the fast one, against 2 then cannot exceed
``1 + fast/slow`` ~ 1.5x, whatever the code; (2) the vCPUs share one core's resources: two
threads of independent multiply-add chains, or of random reads from a shared table, take longer
on twice the work than one thread on once the work. So at N >= 100,000 the idle block runs
``IDLE_ROUNDS`` rounds instead of alternating steps: each round probes the host, times one
1-thread and one 2-thread step, and probes again. Probing is the loop pinned to each CPU in turn
and the two pair kernels' weak scaling (:class:`_Host`). The check is made on the
"clean" rounds, where both probes say two cores at one speed (:func:`clean`: the loop's times
within ``HOST_MATCH``, the pair kernels' weak scaling at most ``PAIR_MAX``): the median of those
rounds' own 1-thread / 2-thread ratios, with at least ``MIN_CLEAN`` of them (else it is
reported not measured). The medians over all rounds and the
CPUs' bound (:func:`host_bound`) are reported beside it in the table and the check's line. The
JSON keeps every round's probes and times. The probes are plain kernels, independent of the
step's code, and their limits are fixed in this file.

Targets (checked for the layer the package picks by default, the first of ``--layers``):

- busy: the 2-thread step at most 10 % slower than the 1-thread step, at every N;
- idle: the 2-thread step at least 1.6x faster than the 1-thread step at N >= 100,000, on the
  clean rounds.

Exit status 1 when a target fails (``TARGET FAILED: ...`` on stderr), 0 otherwise, 2 on bad options.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from step import _build, _loadavg, _sizes, machine_info  # benchmarks/ is the script's folder
from targets import check_line, exit_status

DEFAULT_SIZES = (1_000, 3_000, 10_000, 100_000)
_MARK = "@@THREADS-BENCH-RESULT@@ "
#: the competing process: spins in pure Python, and stops once its parent (the worker) is gone,
#: however the worker ended
_RIVAL = """
import os
parent = os.getppid()
i = 0
while True:
    i += 1
    if i % 1_000_000 == 0 and os.getppid() != parent:
        break
"""
T_BUSY_SLOWER = 0.10
T_IDLE_N, T_IDLE_SPEEDUP = 100_000, 1.6
#: the host probes (idle block, N >= T_IDLE_N; see the module docstring), before and after every
#: round of one 1-thread and one 2-thread step: a pure-Python loop of PROBE_LOOPS steps on each
#: usable CPU in turn, and the pair kernels' weak scaling (PAIR_ILP_REPS chains' steps, PAIR_READS
#: reads of a PAIR_TABLE-number table, per thread). A round is "clean" when the loop's times lie
#: within HOST_MATCH of each other and the pair kernels' two-thread time is at most PAIR_MAX of
#: their one-thread time; the idle check is made on the clean rounds when there are at least
#: MIN_CLEAN of them (else it is reported not measured)
PROBE_LOOPS = 600_000
PAIR_ILP_REPS, PAIR_READS, PAIR_TABLE = 3_000_000, 1_000_000, 4_000_000
HOST_MATCH = 1.2
PAIR_MAX = 1.15
MIN_CLEAN = 8
IDLE_ROUNDS = 80


def steps_for(n: int, repeats: int) -> int:
    """Steps per thread count: ``repeats`` at N = 1,000, fewer for larger N, at least 20 (the
    tuner's trial takes 12 of them)."""
    return max(20, repeats * 1_000 // max(n, 1))


def _pair_kernels():
    """Two plain Numba kernels for the pair probe, one chunk of work per thread (``parts``):
    ``ilp``, eight independent multiply-add chains (the core's arithmetic throughput, which two
    threads on one physical core share), and ``gather``, random reads from a table shared by
    the threads (the memory system's parallelism, as the k-NN search and the rules use it)."""
    import numba as nb

    @nb.njit(parallel=True, cache=False)
    def ilp(parts, reps):
        out = np.zeros(parts)
        for p in nb.prange(parts):
            a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 1.0 + p
            for _ in range(reps):
                a0, a1, a2, a3 = (
                    a0 * 0.9999 + 0.5,
                    a1 * 0.9999 + 0.5,
                    a2 * 0.9999 + 0.5,
                    a3 * 0.9999 + 0.5,
                )
                a4, a5, a6, a7 = (
                    a4 * 0.9999 + 0.5,
                    a5 * 0.9999 + 0.5,
                    a6 * 0.9999 + 0.5,
                    a7 * 0.9999 + 0.5,
                )
            out[p] = a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7
        return out

    @nb.njit(parallel=True, cache=False)
    def gather(parts, table, idx):
        out = np.zeros(parts)
        for p in nb.prange(parts):
            s = 0.0
            for j in range(idx.shape[1]):
                s += table[idx[p, j]]
            out[p] = s
        return out

    return ilp, gather


class _Host:
    """The host probes of one idle block (see the module docstring)."""

    def __init__(self):
        self.everywhere = set(os.sched_getaffinity(0))
        self.cpus = sorted(self.everywhere)[:8]
        self.ilp, self.gather = _pair_kernels()
        rng = np.random.default_rng(0)
        self.table = rng.random(PAIR_TABLE)
        self.idx = rng.integers(0, PAIR_TABLE, (2, PAIR_READS))
        self.ilp(2, 10)  # compile and touch
        self.gather(2, self.table, self.idx)

    def cpu(self, cpu: int) -> float:
        """Milliseconds of the probe loop on ``cpu`` (this thread pinned to it, then let go)."""
        os.sched_setaffinity(0, {cpu})
        try:
            t0 = time.perf_counter()
            s = 0
            for i in range(PROBE_LOOPS):
                s += i * i
            return (time.perf_counter() - t0) * 1e3
        finally:
            os.sched_setaffinity(0, self.everywhere)

    def pair(self) -> tuple[float, float]:
        """Weak scaling of the two pair kernels: the time of two chunks on two threads over one
        chunk on one thread (1.0: two independent cores; up to 2.0: one core's worth)."""
        import numba as nb

        out = []
        for f, args in ((self.ilp, (PAIR_ILP_REPS,)), (self.gather, (self.table, self.idx))):
            t = {}
            for th in (1, 2):
                nb.set_num_threads(th)
                t0 = time.perf_counter()
                f(th, *args)
                t[th] = time.perf_counter() - t0
            out.append(t[2] / t[1])
        return out[0], out[1]

    def probe(self) -> dict:
        return {"cpu_ms": [self.cpu(c) for c in self.cpus], "pair": list(self.pair())}


def host_bound(cpu_ms: list[float]) -> float:
    """The best 2-thread speed-up over 1 thread the CPUs' speeds allow, from their probe times:
    1 thread on the fastest CPU against the two fastest working together, ``1 + s2 / s1``
    (speeds s = 1 / time). 2.0 at one speed; ~1.56 with one at 25 ms and the other at 45 ms."""
    t = sorted(cpu_ms)
    return 1.0 + t[0] / t[1] if len(t) > 1 else 1.0


def clean(probes: list[dict]) -> bool:
    """Whether a round's probes (before and after its steps) say the host gave it two cores:
    every CPU at one speed (probe times within :data:`HOST_MATCH` of each other) and the pair
    kernels' weak scaling at most :data:`PAIR_MAX`."""
    cpu = [t for p in probes for t in p["cpu_ms"]]
    pair = [x for p in probes for x in p["pair"]]
    return max(cpu) <= HOST_MATCH * min(cpu) and max(pair) <= PAIR_MAX


def _rounds(n: int, rounds: int, warmup: int) -> list[dict]:
    """The idle check's measurement at large N: ``rounds`` rounds, each the host probes, one
    step at 1 thread and one at 2, the probes again (one record per round)."""
    import swarmguard as sg

    host = _Host()
    state, params = _warm(n, warmup)
    out = []
    for _ in range(rounds):
        before = host.probe()
        t = {}
        for th in (1, 2):
            sg.set_threads(th)
            t0 = time.perf_counter()
            state = sg.step(state, params)
            t[th] = (time.perf_counter() - t0) * 1e3
        after = host.probe()
        out.append({"probes": [before, after], "one_ms": t[1], "two_ms": t[2],
                    "clean": clean([before, after]), "bound": host_bound(before["cpu_ms"])})  # fmt: skip
    sg.set_threads(None)
    return out


def summarize_rounds(rounds: list[dict]) -> dict:
    """Medians over all rounds (``one_ms``, ``two_ms``, ``speedup``) and over the clean ones
    (``clean_*``, None when there are none), their number and the median CPUs' bound."""
    one = [r["one_ms"] for r in rounds]
    two = [r["two_ms"] for r in rounds]
    c = [r for r in rounds if r["clean"]]
    c1 = float(np.median([r["one_ms"] for r in c])) if c else None
    c2 = float(np.median([r["two_ms"] for r in c])) if c else None
    # the clean rounds' speed-up is the median of their own ratios: a round pairs its two steps
    # a fraction of a second apart, while the rounds' times differ with the host's speed
    return {
        "steps": len(rounds),
        "one_ms": float(np.median(one)),
        "two_ms": float(np.median(two)),
        "speedup": float(np.median(one) / np.median(two)),
        "clean_rounds": len(c),
        "clean_one_ms": c1,
        "clean_two_ms": c2,
        "clean_speedup": float(np.median([r["one_ms"] / r["two_ms"] for r in c])) if c else None,
        "host_bound": float(np.median([r["bound"] for r in rounds])),
    }


def _warm(n: int, warmup: int):
    """step.py's workload at size ``n``, after ``warmup`` steps at 1 thread and at 2. At 2
    threads, also the tuner's first trial at this size (``trial`` steps per setting, half of
    them serial): timed, its serial steps would sit among the 2-thread ones and pull their
    median toward the 1-thread time. Returns ``(state, params)``."""
    import swarmguard as sg

    state, params = _build(n)
    for th in (1, 2):
        sg.set_threads(th)
        extra = 2 * sg.threads.TUNER.trial if th == 2 and sg.threads.STATE.tune else 0
        for _ in range(warmup + extra):
            state = sg.step(state, params)
    return state, params


def _measure(n: int, repeats: int, warmup: int) -> dict:
    import swarmguard as sg

    state, params = _warm(n, warmup)
    times: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(steps_for(n, repeats)):
        for th in (1, 2):
            sg.set_threads(th)
            t0 = time.perf_counter()
            state = sg.step(state, params)
            times[th].append(time.perf_counter() - t0)
    sg.set_threads(None)
    med = {th: float(np.median(v)) * 1e3 for th, v in times.items()}
    return {
        "n": n,
        "steps": len(times[1]),
        "one_ms": med[1],
        "two_ms": med[2],
        "speedup": med[1] / med[2],
        "one_iqr_ms": float(np.subtract(*np.percentile(times[1], [75, 25]))) * 1e3,
        "two_iqr_ms": float(np.subtract(*np.percentile(times[2], [75, 25]))) * 1e3,
    }


def worker(sizes: list[int], repeats: int, warmup: int, tune: bool) -> dict:
    import swarmguard as sg

    sg.set_threads(None, tune=tune)
    blocks = {}
    for block in ("idle", "busy"):
        rival = None
        if block == "busy":
            rival = subprocess.Popen([sys.executable, "-c", _RIVAL])
            time.sleep(0.5)
        try:
            load = _loadavg()
            rows = []
            for n in sizes:
                print(f"  {block} N={n:,} ...", file=sys.stderr, flush=True)
                if block == "idle" and n >= T_IDLE_N:
                    rounds = _rounds(n, max(IDLE_ROUNDS, steps_for(n, repeats)), warmup)
                    rows.append({"n": n, **summarize_rounds(rounds), "rounds": rounds})
                else:
                    rows.append(_measure(n, repeats, warmup))
            blocks[block] = {"loadavg_before": load, "rows": rows}
        finally:
            if rival is not None:
                rival.kill()
                rival.wait()
    return {
        "settings": sg.threads.settings().as_dict(),
        "tuner_choices": {f"{k[0]}t/2^{k[1]}": v for k, v in sg.threads.TUNER.choices().items()},
        "blocks": blocks,
    }


def _run_worker(layer: str, args) -> dict:
    env = dict(os.environ, NUMBA_THREADING_LAYER=layer)
    cmd = [
        sys.executable, os.path.abspath(__file__), "--worker", "--sizes",
        ",".join(map(str, args.sizes)), "--repeats", str(args.repeats), "--warmup",
        str(args.warmup),
    ] + (["--no-tune"] if args.no_tune else [])  # fmt: skip
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, env=env, check=False)
    if proc.returncode != 0:
        sys.stdout.write(proc.stdout)
        raise SystemExit(f"worker for layer {layer} failed with exit status {proc.returncode}")
    for line in proc.stdout.splitlines():
        if line.startswith(_MARK):
            return json.loads(line[len(_MARK) :])
    raise SystemExit(f"worker for layer {layer} printed no result:\n{proc.stdout}")


def checks(res: dict) -> list[str]:
    out = []
    for row in res["blocks"]["busy"]["rows"]:
        slower = row["two_ms"] / row["one_ms"] - 1.0
        out.append(
            check_line(
                f"busy, N={row['n']:,}: 2 threads at most {T_BUSY_SLOWER:.0%} slower than 1: "
                f"{row['two_ms']:.3f} / {row['one_ms']:.3f} ms = {slower:+.1%}",
                slower <= T_BUSY_SLOWER,
            )
        )
    big = [r for r in res["blocks"]["idle"]["rows"] if r["n"] >= T_IDLE_N]
    for row in big:
        head = f"idle, N={row['n']:,}: 2 threads >= {T_IDLE_SPEEDUP}x faster than 1: "
        if "clean_rounds" not in row:  # a row without the host probes (an older JSON)
            out.append(
                check_line(
                    f"{head}{row['one_ms']:.1f} / {row['two_ms']:.1f} ms = {row['speedup']:.2f}x",
                    row["speedup"] >= T_IDLE_SPEEDUP,
                )
            )
            continue
        raw = (
            f"all {row['steps']} rounds {row['one_ms']:.1f} / {row['two_ms']:.1f} ms = "
            f"{row['speedup']:.2f}x, the CPUs' bound {row['host_bound']:.2f}x"
        )
        k = row["clean_rounds"]
        if k < MIN_CLEAN:
            out.append(check_line(
                f"{head}only {k} of {row['steps']} rounds on two cores (need {MIN_CLEAN}); "
                f"{raw}", None))  # fmt: skip
            continue
        sp = row["clean_speedup"]
        out.append(
            check_line(
                f"{head}{k} of {row['steps']} rounds on two cores: their median 1/2 {sp:.2f}x "
                f"(medians {row['clean_one_ms']:.1f} / {row['clean_two_ms']:.1f} ms); {raw}",
                sp >= T_IDLE_SPEEDUP,
            )
        )
    if not big:
        out.append(check_line(f"idle 2-thread speed-up at N >= {T_IDLE_N:,}", None))
    return out


def report(info: dict, results: dict[str, dict], check_rows: list[str], args) -> str:
    lines = [
        "# swarmguard threads benchmark",
        "",
        f"- date: {info['date']}; swarmguard checkout {info['git']}",
        f"- machine: {info['cpu']}; {info['uname']}; CPUs {info['cpu_count']} "
        f"({info['cpus_usable']} usable)",
        f"- python {info['python']}, numpy {info['numpy']}, numba {info['numba']}; "
        f"tuner {'off' if args.no_tune else 'on'}",
        "",
        "| layer | block | load before | N | 1 thread ms | 2 threads ms | 1/2 | steps "
        "| rounds on two cores | their 1/2 | CPUs' bound |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for layer, res in results.items():
        got = res["settings"]["layer_loaded"]
        for block, b in res["blocks"].items():
            for row in b["rows"]:
                if "clean_rounds" in row:
                    sp = row["clean_speedup"]
                    h = (f"{row['clean_rounds']} | {'-' if sp is None else f'{sp:.2f}'} "
                         f"| {row['host_bound']:.2f}")  # fmt: skip
                else:
                    h = "- | - | -"
                lines.append(
                    f"| {layer} ({got}) | {block} | {b['loadavg_before']} | {row['n']:,} "
                    f"| {row['one_ms']:.3f} | {row['two_ms']:.3f} | {row['speedup']:.2f} "
                    f"| {row['steps']} | {h} |"
                )
    lines += ["", "Thread settings per layer:", ""]
    for layer, res in results.items():
        lines.append(f"- {layer}: {res['settings']}; tuner choices {res['tuner_choices']}")
    lines += ["", f"## Checks (layer {args.layers[0]})", "", *check_rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=_sizes, default=list(DEFAULT_SIZES))
    ap.add_argument(
        "--layers",
        type=lambda s: [x.strip() for x in s.split(",") if x.strip()],
        default=["tbb", "omp"],
        help="Numba threading layers, one worker each; the first is checked (default tbb,omp)",
    )
    ap.add_argument("--repeats", type=int, default=200, help="steps per thread count at N=1,000")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--no-tune", action="store_true", help="the step's tuner off")
    ap.add_argument("--json", metavar="PATH")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.warmup < 1:
        ap.error("--repeats and --warmup must be >= 1")
    bad = [x for x in args.layers if x not in ("tbb", "omp", "workqueue")]
    if bad or not args.layers:
        ap.error(f"--layers: expected some of tbb, omp, workqueue, got {bad or args.layers}")
    if args.worker:
        print(_MARK + json.dumps(worker(args.sizes, args.repeats, args.warmup, not args.no_tune)))
        return 0
    info = machine_info()
    results = {}
    for layer in args.layers:
        print(f"layer {layer} ...", file=sys.stderr, flush=True)
        results[layer] = _run_worker(layer, args)
    info["loadavg_end"] = _loadavg()
    check_rows = checks(results[args.layers[0]])
    print(report(info, results, check_rows, args))
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(
                {"machine": info, "options": vars(args), "results": results, "checks": check_rows},
                f,
                indent=2,
            )
            f.write("\n")
    return exit_status(check_rows)


if __name__ == "__main__":
    raise SystemExit(main())
