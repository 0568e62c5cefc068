"""The large-N levers of issue 15 side by side in one process: the k-NN cell size and the rules in
cell order, each on and off, interleaved step by step on benchmarks/step.py's workload.

    .venv/bin/python benchmarks/cell_order.py 100000 --rounds 12 --threads 2
    .venv/bin/python benchmarks/cell_order.py 1000000 --rounds 5 --threads 1

Per round every setting steps once from the same state (the order reversed every other round, so
a drift of the machine's speed falls on all alike), and the steps' results are checked to be the
same bits (the levers change only the time). Settings: ``neighbors._CELL_FILL`` 1 (cells of
k + 1 UAVs, the old edge) or its default 1/4, and ``simulate.CELL_RULES`` off or on (with
``CELL_RULES_MIN_N`` lowered to N, so the rules run in cell order at any N given). The thread
tuner is off: ``--threads 2`` runs the parallel builds above the work threshold. Prints the
median wall time per setting and its speed-up over the first. A study: exits 0.
"""

from __future__ import annotations

import argparse
import importlib
import os
import time

import numpy as np

import swarmguard as sg
from step import _build
from swarmguard import neighbors

simulate = importlib.import_module("swarmguard.simulate")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", type=int)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    sg.set_threads(args.threads, tune=False)
    simulate.CELL_RULES_MIN_N = min(simulate.CELL_RULES_MIN_N, max(args.n, 97))
    fill = neighbors._CELL_FILL
    settings = [(1.0, False), (fill, False), (1.0, True), (fill, True)]
    state, params = _build(args.n)

    def use(s):
        neighbors._CELL_FILL, simulate.CELL_RULES = s

    for s in settings:  # load the kernels, and the thread's workspaces, for each
        use(s)
        sg.step(state, params)
    times: dict = {s: [] for s in settings}
    load = [round(x, 2) for x in os.getloadavg()]
    for r in range(args.rounds):
        out = {}
        for s in settings if r % 2 == 0 else settings[::-1]:
            use(s)
            t0 = time.perf_counter()
            out[s] = sg.step(state, params)
            times[s].append(time.perf_counter() - t0)
        first = out[settings[0]]
        for s in settings[1:]:
            assert first.pos.tobytes() == out[s].pos.tobytes(), s
            assert first.psi.tobytes() == out[s].psi.tobytes(), s
        state = first
    base = float(np.median(times[settings[0]]))
    print(f"N={args.n:,}, {args.threads} thread(s), {args.rounds} rounds; load before {load}, "
          f"after {[round(x, 2) for x in os.getloadavg()]}")  # fmt: skip
    print("| cell fill | rules in cell order | median ms | speed-up |")
    print("|---:|---|---:|---:|")
    for s in settings:
        m = float(np.median(times[s]))
        print(f"| {s[0]:g} | {'yes' if s[1] else 'no'} | {m * 1e3:.1f} | {base / m:.3f} |")
    use((fill, True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
