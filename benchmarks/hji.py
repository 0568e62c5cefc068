"""HJI solver benchmark: wall time, peak memory and accuracy of the air3D tube (issue 4).

air3D (va = vb = 5, |u|, |d| <= 1, R = 5) on [-6, 20] x [-10, 10] x [0, 2 pi), horizon 2.8, for the
given grid sizes and presets. It reports the wall time (median of the repeats, first call compiled
separately), the tracemalloc peak, the tube's volume fraction (about 26 % is the known result), and
the no-manoeuvre tube's error against its closed form near the zero level set.

    .venv/bin/python benchmarks/hji.py --sizes 51,101 --presets high --unfused --memory

Max RSS is the process's high-water mark so far (it includes the earlier rows).

Targets (issue 4), checked for the rows measured (fused path, preset "high"): 51³ under 5 s and
101³ under 90 s (median wall time), and 101³ under 2 GB of memory (the process max RSS and, with
``--memory``, the tracemalloc peak). Exit status: 0 when no target fails (a target whose row was
not measured is skipped), 1 when one fails (one ``TARGET FAILED: ...`` line each on stderr).
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
import sys
import time
import tracemalloc

import numba
import numpy as np

from swarmguard.reach import Air3D, Grid, backward_reachable_tube, straight_line_conflict
from targets import check_line, exit_status  # benchmarks/ is the script's folder

#: targets: (grid size, preset) -> median wall time limit [s]; memory limit at 101³ [MB]
T_WALL_S = {(51, "high"): 5.0, (101, "high"): 90.0}
T_MEMORY_N, T_MEMORY_PRESET, T_MEMORY_MB = 101, "high", 2048.0


def grid(n: int) -> Grid:
    return Grid.from_bounds([-6.0, -10.0, 0.0], [20.0, 10.0, 2 * np.pi], (n, n, n), (0, 0, 1))


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def checks(rows: list[dict]) -> list[tuple[str, bool | None]]:
    """``(line, ok)`` per target (fused path); ``ok`` None for a target whose size and preset the
    run did not measure."""
    out: list[tuple[str, bool | None]] = []
    measured = {(r["n"], r["preset"]) for r in rows if r["fused"]}
    for n, preset in T_WALL_S:
        if (n, preset) not in measured:
            out.append(
                (f"{n}^3 {preset} fused under {T_WALL_S[n, preset]:g} s: not measured", None)
            )
    if (T_MEMORY_N, T_MEMORY_PRESET) not in measured:
        out.append((f"{T_MEMORY_N}^3 {T_MEMORY_PRESET} fused under {T_MEMORY_MB:.0f} MB: not "
                    "measured", None))  # fmt: skip
    for r in rows:
        if not r["fused"]:
            continue
        limit = T_WALL_S.get((r["n"], r["preset"]))
        if limit is not None:
            ok = r["wall_s"] < limit
            out.append((f"{r['n']}^3 {r['preset']} fused under {limit:g} s: median "
                        f"{r['wall_s']:.2f} s", ok))  # fmt: skip
        if (r["n"], r["preset"]) == (T_MEMORY_N, T_MEMORY_PRESET):
            used = [r["max_rss_mb"]] + ([r["peak_mb"]] if r["peak_mb"] is not None else [])
            ok = max(used) < T_MEMORY_MB
            peak = "not traced" if r["peak_mb"] is None else f"{r['peak_mb']:.0f} MB"
            out.append((f"{r['n']}^3 {r['preset']} fused under {T_MEMORY_MB:.0f} MB: max RSS "
                        f"{r['max_rss_mb']:.0f} MB, tracemalloc peak {peak}", ok))  # fmt: skip
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="51")
    ap.add_argument("--presets", default="low,medium,high")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument(
        "--unfused", action="store_true",
        help="also time the per-axis path (the fused kernel's oracle) in the same run",
    )  # fmt: skip
    ap.add_argument("--memory", action="store_true", help="one more run under tracemalloc")
    args = ap.parse_args()
    print(f"# HJI benchmark, {time.strftime('%Y-%m-%d')}, {platform.processor() or platform.machine()}"
          f", {os.cpu_count()} CPUs, numba threads {numba.get_num_threads()}\n")  # fmt: skip
    for fuse in (True, False):  # compile both paths
        backward_reachable_tube(grid(9), Air3D(), np.ones((9, 9, 9)), 0.1, "high", fuse=fuse)
    print("| grid | preset | path | wall s (median) | peak MB (tracemalloc) | max RSS MB "
          "| tube volume | no-manoeuvre error near 0 |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        g = grid(n)
        target = np.hypot(g.states[..., 0], g.states[..., 1]) - 5.0
        exact = straight_line_conflict(g, Air3D(), 5.0, 2.8)
        for preset in args.presets.split(","):
            for fuse in (True, False) if args.unfused else (True,):
                times = []
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    _, v = backward_reachable_tube(g, Air3D(), target, 2.8, preset, fuse=fuse)
                    times.append(time.perf_counter() - t0)
                peak_mb = None
                if args.memory:
                    tracemalloc.start()
                    backward_reachable_tube(g, Air3D(), target, 2.8, preset, fuse=fuse)
                    peak_mb = tracemalloc.get_traced_memory()[1] / 2**20
                    tracemalloc.stop()
                peak = "-" if peak_mb is None else f"{peak_mb:.0f}"
                still = Air3D(u_bound=0.0, d_bound=0.0)
                _, s = backward_reachable_tube(g, still, target, 2.8, preset, fuse=fuse)
                err = np.abs(s[0] - exact)[np.abs(exact) < 1.0].max()
                print(
                    f"| {n}^3 | {preset} | {'fused' if fuse else 'per-axis'} "
                    f"| {statistics.median(times):.2f} | {peak} | {_peak_rss_mb():.0f} "
                    f"| {(v[0] < 0).mean():.4f} | {err:.3f} |",
                    flush=True,
                )
                rows.append(
                    {
                        "n": n,
                        "preset": preset,
                        "fused": fuse,
                        "wall_s": statistics.median(times),
                        "peak_mb": peak_mb,
                        "max_rss_mb": _peak_rss_mb(),
                    }
                )
    lines = [check_line(line, ok) for line, ok in checks(rows)]
    print("\n## Checks\n")
    print("\n".join(lines))
    return exit_status(lines)


if __name__ == "__main__":
    sys.exit(main())
