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

At every N >= 100,000 each block also times two plain Numba kernels the same way, one call per
thread count in turn, as a control for the host: ``compute`` (arithmetic on 200,000 numbers, no
memory traffic) and ``gather`` (random reads from a 64 MB table, as a k-NN search makes from a
large state). On a VM whose host shares its caches and memory bus with other tenants, the gather
can scale well below 2x while the compute kernel scales 2x. The step at large N is memory-bound
too, but reads memory in another pattern: the control says whether the host gave the block its
two cores and its memory bandwidth, not what the step's ratio will be (in seven runs of the
seventeenth session the two did not move together; benchmarks/README.md, "The host control").
The control is reported beside the check; it does not change it.

Targets (checked for the layer the package picks by default, the first of ``--layers``):

- busy: the 2-thread step at most 10 % slower than the 1-thread step, at every N;
- idle: the 2-thread step at least 1.6x faster than the 1-thread step at N >= 100,000.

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


def steps_for(n: int, repeats: int) -> int:
    """Steps per thread count: ``repeats`` at N = 1,000, fewer for larger N, at least 20 (the
    tuner's trial takes 12 of them)."""
    return max(20, repeats * 1_000 // max(n, 1))


def _control_kernels():
    import numba as nb

    @nb.njit(parallel=True, cache=False)
    def compute(x, reps):
        out = np.empty_like(x)
        for i in nb.prange(x.size):
            v = x[i]
            for _ in range(reps):
                v = np.sqrt(v * v + 0.5) * 0.7
            out[i] = v
        return out

    @nb.njit(parallel=True, cache=False)
    def gather(table, idx):
        s = 0.0
        for i in nb.prange(idx.size):
            s += table[idx[i]]
        return s

    return compute, gather


def _control(calls: int) -> dict:
    """The host control: 1-thread and 2-thread medians of a compute and a gather kernel, the
    calls alternating between thread counts as the steps do. ~0.1 s a call at 1 thread."""
    import numba as nb

    compute, gather = _control_kernels()
    rng = np.random.default_rng(0)
    x = rng.random(200_000)
    table = rng.random(8_000_000)  # 64 MB: far above any cache
    idx = rng.integers(0, table.size, 6_000_000)
    work = {"compute": lambda: compute(x, 60), "gather": lambda: gather(table, idx)}
    out = {}
    for name, f in work.items():
        f()  # compile and touch
        times: dict[int, list[float]] = {1: [], 2: []}
        for _ in range(calls):
            for th in (1, 2):
                nb.set_num_threads(th)
                t0 = time.perf_counter()
                f()
                times[th].append(time.perf_counter() - t0)
        one, two = float(np.median(times[1])) * 1e3, float(np.median(times[2])) * 1e3
        out[name] = {"one_ms": one, "two_ms": two, "speedup": one / two}
    return out


def _measure(n: int, repeats: int, warmup: int) -> dict:
    import swarmguard as sg

    state, params = _build(n)
    for th in (1, 2):
        sg.set_threads(th)
        # at 2 threads, also the tuner's first trial at this size (``trial`` steps per setting,
        # half of them serial): timed, its serial steps would sit among the 2-thread ones and
        # pull their median toward the 1-thread time; the trial's cost is its own line below
        extra = 2 * sg.threads.TUNER.trial if th == 2 and sg.threads.STATE.tune else 0
        for _ in range(warmup + extra):
            state = sg.step(state, params)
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
                rows.append(_measure(n, repeats, warmup))
                if n >= T_IDLE_N:
                    rows[-1]["control"] = _control(rows[-1]["steps"])
                    sg.set_threads(None)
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
        ctl = row.get("control")
        host = (
            f" (host control in the same block: plain gather {ctl['gather']['speedup']:.2f}x, "
            f"plain compute {ctl['compute']['speedup']:.2f}x)"
            if ctl
            else ""
        )
        out.append(
            check_line(
                f"idle, N={row['n']:,}: 2 threads >= {T_IDLE_SPEEDUP}x faster than 1: "
                f"{row['one_ms']:.1f} / {row['two_ms']:.1f} ms = {row['speedup']:.2f}x{host}",
                row["speedup"] >= T_IDLE_SPEEDUP,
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
        "| plain gather 1/2 | plain compute 1/2 |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for layer, res in results.items():
        got = res["settings"]["layer_loaded"]
        for block, b in res["blocks"].items():
            for row in b["rows"]:
                ctl = row.get("control")
                c = (
                    f"{ctl['gather']['speedup']:.2f} | {ctl['compute']['speedup']:.2f}"
                    if ctl
                    else "- | -"
                )
                lines.append(
                    f"| {layer} ({got}) | {block} | {b['loadavg_before']} | {row['n']:,} "
                    f"| {row['one_ms']:.3f} | {row['two_ms']:.3f} | {row['speedup']:.2f} "
                    f"| {row['steps']} | {c} |"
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
