"""HJI solver benchmark: wall time, peak memory and accuracy of the air3D tube (issue 4).

air3D (va = vb = 5, |u|, |d| <= 1, R = 5) on [-6, 20] x [-10, 10] x [0, 2 pi), horizon 2.8, for the
given grid sizes and presets. It reports the wall time (median of the repeats, first call compiled
separately), the tracemalloc peak, the tube's volume fraction (about 26 % is the known result), and
the no-manoeuvre tube's error against its closed form near the zero level set.

    .venv/bin/python benchmarks/hji.py --sizes 51 --presets high
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
import tracemalloc

import numpy as np

from swarmguard.reach import Air3D, Grid, backward_reachable_tube, straight_line_conflict


def grid(n: int) -> Grid:
    return Grid.from_bounds([-6.0, -10.0, 0.0], [20.0, 10.0, 2 * np.pi], (n, n, n), (0, 0, 1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="51")
    ap.add_argument("--presets", default="low,medium,high")
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args()
    print(f"# HJI benchmark, {time.strftime('%Y-%m-%d')}, {platform.processor() or platform.machine()}"
          f", {os.cpu_count()} CPUs\n")  # fmt: skip
    backward_reachable_tube(grid(9), Air3D(), np.ones((9, 9, 9)), 0.1, "high")  # compile
    print("| grid | preset | wall s (median) | peak MB | tube volume | no-manoeuvre error near 0 |")
    print("|---|---|---|---|---|---|")
    for n in (int(s) for s in args.sizes.split(",")):
        g = grid(n)
        target = np.hypot(g.states[..., 0], g.states[..., 1]) - 5.0
        exact = straight_line_conflict(g, Air3D(), 5.0, 2.8)
        for preset in args.presets.split(","):
            times = []
            for _ in range(args.repeats):
                tracemalloc.start()
                t0 = time.perf_counter()
                _, v = backward_reachable_tube(g, Air3D(), target, 2.8, preset)
                times.append(time.perf_counter() - t0)
                peak = tracemalloc.get_traced_memory()[1] / 2**20
                tracemalloc.stop()
            _, s = backward_reachable_tube(g, Air3D(u_bound=0.0, d_bound=0.0), target, 2.8, preset)
            err = np.abs(s[0] - exact)[np.abs(exact) < 1.0].max()
            print(
                f"| {n}^3 | {preset} | {statistics.median(times):.2f} | {peak:.0f} "
                f"| {(v[0] < 0).mean():.4f} | {err:.3f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
