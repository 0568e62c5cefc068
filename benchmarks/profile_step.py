"""Where a compiled step's time goes at one N: the steps' wall times and a cProfile by function.

    .venv/bin/python benchmarks/profile_step.py 1000000 --steps 3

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
    args = ap.parse_args(argv)
    print(f"N={args.n:,}; load before {[round(x, 2) for x in os.getloadavg()]}")
    state, params = _build(args.n)
    state = sg.step(state, params)  # load or compile the kernels
    times = []
    for _ in range(args.steps):
        t0 = time.perf_counter()
        state = sg.step(state, params)
        times.append(time.perf_counter() - t0)
    print(f"step median {np.median(times) * 1e3:.1f} ms over {args.steps} steps; "
          f"threads {sg.threads.settings()}; tuner {sg.threads.TUNER.choices()}")  # fmt: skip
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(args.steps):
        state = sg.step(state, params)
    prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(args.top)
    print(out.getvalue())
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"max RSS {rss:.0f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
