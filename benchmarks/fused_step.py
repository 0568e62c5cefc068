"""The fused small-N rule step against the multi-call step, interleaved step by step (issue 15).

    .venv/bin/python benchmarks/fused_step.py            # N = 10, 100, 1,000; ~20 s

benchmarks/step.py's workload; each step alternates ``simulate.FUSED_RULES`` on and off, so a
change of load hits both; medians in ms. No target (a study): exits 0.
"""

from __future__ import annotations

import argparse
import importlib
import os
import time

import numpy as np

import swarmguard as sg
from step import _build, _sizes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=_sizes, default=[10, 100, 1_000])
    ap.add_argument("--repeats", type=int, default=2000, help="steps per setting at N < 1,000")
    args = ap.parse_args(argv)
    sim = importlib.import_module("swarmguard.simulate")
    print(f"load before: {[round(x, 2) for x in os.getloadavg()]}; {sg.threads.settings()}")
    print("\n| N | fused ms | multi-call ms | saved µs |\n|---:|---:|---:|---:|")
    for n in args.sizes:
        state, params = _build(n)
        for _ in range(5):
            state = sg.step(state, params)
        times: dict[bool, list[float]] = {True: [], False: []}
        for _ in range(max(50, args.repeats if n < 1000 else args.repeats * 300 // n)):
            for fused in (True, False):
                sim.FUSED_RULES = fused
                t0 = time.perf_counter()
                state = sg.step(state, params)
                times[fused].append(time.perf_counter() - t0)
        sim.FUSED_RULES = True
        a, b = (float(np.median(times[f])) * 1e3 for f in (True, False))
        print(f"| {n:,} | {a:.4f} | {b:.4f} | {(b - a) * 1e3:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
