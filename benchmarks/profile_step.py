"""Where a compiled step's time goes at one N: the steps' wall times and a cProfile by function.

    .venv/bin/python benchmarks/profile_step.py 1000000 --steps 3
    .venv/bin/python benchmarks/profile_step.py 100000 --threads 1,2   # one block per count

With ``--threads`` the profile is taken once per thread count (``set_threads``; the tuner off, so
2 threads run the parallel builds above the work threshold), the blocks one after the other, and
a last table puts each function's time per step side by side (its ratio: how it scaled).
``--cpu`` profiles the process's CPU time instead of the wall clock (``time.process_time``: both
threads' time; on a loaded machine the wall clock mostly measures the wait for a core): a
parallel kernel that scales shows about the same CPU time at 2 threads as at 1, and serial work
shows as the same time in both.

benchmarks/step.py's workload. Each compiled kernel shows up as one Python-level call, so the
table's ``tottime`` of a kernel is its whole run time. No target (a study): exits 0.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import resource
import time

import numpy as np

import swarmguard as sg
from step import _build


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", type=int)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--top", type=int, default=14)
    ap.add_argument("--threads", help="thread counts to profile one after the other, e.g. 1,2")
    ap.add_argument("--cpu", action="store_true", help="profile CPU time, not wall time")
    args = ap.parse_args(argv)
    counts = [None]
    if args.threads:
        try:
            counts = [int(x) for x in args.threads.split(",")]
        except ValueError:
            ap.error(f"--threads: expected integers separated by commas, got {args.threads!r}")
    state, params = _build(args.n)
    per_call: dict = {}
    for th in counts:
        if th is not None:
            sg.set_threads(th, tune=False)
        print(f"N={args.n:,}, threads {th or 'default'}; load before "
              f"{[round(x, 2) for x in os.getloadavg()]}")  # fmt: skip
        state = sg.step(state, params)  # load or compile the kernels
        times = []
        for _ in range(args.steps):
            t0 = time.perf_counter()
            state = sg.step(state, params)
            times.append(time.perf_counter() - t0)
        print(f"step median {np.median(times) * 1e3:.1f} ms over {args.steps} steps; "
              f"threads {sg.threads.settings()}; tuner {sg.threads.TUNER.choices()}")  # fmt: skip
        prof = cProfile.Profile(time.process_time) if args.cpu else cProfile.Profile()
        prof.enable()
        for _ in range(args.steps):
            state = sg.step(state, params)
        prof.disable()
        out = io.StringIO()
        stats = pstats.Stats(prof, stream=out)
        stats.sort_stats("tottime").print_stats(args.top)
        print(out.getvalue())
        per_call[th] = (float(np.median(times)), {
            f"{os.path.basename(f)}:{name}": tt / args.steps
            for (f, _, name), (_, _, tt, _, _) in stats.stats.items()
        })  # fmt: skip
    if len(counts) > 1:
        a, b = counts[0], counts[-1]
        unit = "CPU ms" if args.cpu else "ms"
        print(f"| {unit} per step (functions) | {a} thread(s) | {b} thread(s) | ratio |")
        print("|---|---:|---:|---:|")
        print(f"| step (median, wall ms) | {per_call[a][0] * 1e3:.2f} | {per_call[b][0] * 1e3:.2f} "
              f"| {per_call[a][0] / per_call[b][0]:.2f} |")  # fmt: skip
        names = set(per_call[a][1]) | set(per_call[b][1])
        top = sorted(names, key=lambda k: -max(per_call[a][1].get(k, 0), per_call[b][1].get(k, 0)))
        for k in top[: args.top]:
            x, y = per_call[a][1].get(k, 0.0) * 1e3, per_call[b][1].get(k, 0.0) * 1e3
            print(f"| {k} | {x:.2f} | {y:.2f} | {x / y if y else float('inf'):.2f} |")
        sg.set_threads(None, tune=True)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"max RSS {rss:.0f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
