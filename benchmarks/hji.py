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

hj_reachability (issue 15): when it is installed (``pip install -e ".[hj-reachability]"``), the
same air3D problem on the same grid (same nodes: its periodic axis also leaves out 2 pi) is solved
with ``hj.step`` at ``very_high`` accuracy (WENO5, TVD-RK3, CFL 0.75, global Lax-Friedrichs, the
backward-reachable-tube min), for the sizes up to ``--hj-max`` (default 51), in the same run. Its
first call compiles (XLA) and is timed apart; then ``--repeats`` calls, each right after one
more fused ``high`` solve of ours, so that the two alternate and a change of the machine's speed
hits both (the shared VM's speed drifts by 10-25 % over a minute). The ratio is of the two
medians over those pairs. Reported: the ratio, and the share of nodes
where the two value functions have the same sign. Targets: at 51³, fused ``high`` at least 3x
faster than hj_reachability's ``very_high``, with the sign of V agreeing at >= 99.9 % of the
nodes. ``--json PATH`` writes the rows, the machine, the load and the thread settings.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import sys
import time
import tracemalloc

import numba
import numpy as np

from swarmguard import threads
from swarmguard.reach import Air3D, Grid, backward_reachable_tube, straight_line_conflict
from targets import check_line, exit_status  # benchmarks/ is the script's folder

#: targets: (grid size, preset) -> median wall time limit [s]; memory limit at 101³ [MB]
T_WALL_S = {(51, "high"): 5.0, (101, "high"): 90.0}
T_MEMORY_N, T_MEMORY_PRESET, T_MEMORY_MB = 101, "high", 2048.0
#: against hj_reachability (same run): size, our preset, theirs, speed ratio, sign agreement
T_HJ_N, T_HJ_PRESET, T_HJ_ACCURACY, T_HJ_RATIO, T_HJ_SIGN = 51, "high", "very_high", 3.0, 0.999


def hj_solve(n: int, repeats: int, ours=None) -> dict | None:
    """Solve the benchmark's air3D tube with hj_reachability (None when it is not installed):
    the first call (XLA compilation) apart, then the median of ``repeats`` calls, and V.
    ``ours``: a function solving the same tube with swarmguard, run before each of those calls
    (in turn, so that a change of the machine's speed hits both); its times are returned as
    ``ours_times_s``."""
    try:
        import hj_reachability as hj
        import jax
        import jax.numpy as jnp
    except ImportError as exc:
        print(f"hj_reachability not measured: {exc}", file=sys.stderr)
        return None
    g = hj.Grid.from_lattice_parameters_and_boundary_conditions(
        hj.sets.Box(np.array([-6.0, -10.0, 0.0]), np.array([20.0, 10.0, 2 * np.pi])),
        (n, n, n), periodic_dims=2,
    )  # fmt: skip
    node_gap = float(np.abs(np.asarray(g.states) - grid(n).states).max())
    values = jnp.linalg.norm(g.states[..., :2], axis=-1) - 5.0
    dyn = hj.systems.Air3d(evader_speed=5.0, pursuer_speed=5.0)  # u, d bounds 1: ours
    settings = hj.SolverSettings.with_accuracy(
        T_HJ_ACCURACY, hamiltonian_postprocessor=hj.solver.backwards_reachable_tube
    )

    def solve():
        v = hj.step(settings, dyn, g, 0.0, values, -2.8, progress_bar=False)
        return np.asarray(jax.block_until_ready(v))

    t0 = time.perf_counter()
    solve()
    first = time.perf_counter() - t0
    times, mine, v = [], [], None
    for _ in range(repeats):
        if ours is not None:
            t0 = time.perf_counter()
            ours()
            mine.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        v = solve()
        times.append(time.perf_counter() - t0)
    return {
        "ours_times_s": mine,
        "n": n,
        "accuracy": T_HJ_ACCURACY,
        "first_call_s": first,
        "wall_s": statistics.median(times),
        "times_s": times,
        "v": v,
        "node_gap": node_gap,
        "jax": jax.__version__,
        "hj_reachability": getattr(hj, "__version__", "?"),
        "jax_devices": [str(d) for d in jax.devices()],
    }


def grid(n: int) -> Grid:
    return Grid.from_bounds([-6.0, -10.0, 0.0], [20.0, 10.0, 2 * np.pi], (n, n, n), (0, 0, 1))


def _loadavg() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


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


def hj_checks(rows: list[dict], hj_rows: list[dict]) -> list[tuple[str, bool | None]]:
    """The targets against hj_reachability (None: the size was not measured by both)."""
    ours = {r["n"]: r for r in rows if r["fused"] and r["preset"] == T_HJ_PRESET}
    theirs = {r["n"]: r for r in hj_rows}
    name = f"{T_HJ_N}^3 fused {T_HJ_PRESET} >= {T_HJ_RATIO:g}x faster than hj_reachability {T_HJ_ACCURACY}"
    sign = f"{T_HJ_N}^3 sign of V agrees with hj_reachability at >= {T_HJ_SIGN:.1%} of the nodes"
    if T_HJ_N not in ours or T_HJ_N not in theirs:
        return [(f"{name}: not measured", None), (f"{sign}: not measured", None)]
    a, b = ours[T_HJ_N], theirs[T_HJ_N]
    # against our solves in turn with theirs, where run (hj_solve's ``ours``), else our own row
    mine = b.get("ours_wall_s", a["wall_s"])
    ratio = b["wall_s"] / mine
    return [
        (f"{name}: {b['wall_s']:.2f} / {mine:.2f} s = {ratio:.2f}x", ratio >= T_HJ_RATIO),
        (f"{sign}: {b['sign_agreement']:.4%}", b["sign_agreement"] >= T_HJ_SIGN),
    ]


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
    ap.add_argument(
        "--hj-max", type=int, default=51,
        help="solve with hj_reachability (if installed) up to this size (0: never; default 51)",
    )  # fmt: skip
    ap.add_argument("--json", metavar="PATH", help="also write the rows and settings as JSON")
    args = ap.parse_args()
    load_start = _loadavg()
    print(f"# HJI benchmark, {time.strftime('%Y-%m-%d')}, {platform.processor() or platform.machine()}"
          f", {os.cpu_count()} CPUs, numba threads {numba.get_num_threads()}, load {load_start}, "
          f"thread settings {threads.settings().as_dict()}\n")  # fmt: skip
    for fuse in (True, False):  # compile both paths
        backward_reachable_tube(grid(9), Air3D(), np.ones((9, 9, 9)), 0.1, "high", fuse=fuse)
    print("| grid | preset | path | wall s (median) | peak MB (tracemalloc) | max RSS MB "
          "| tube volume | no-manoeuvre error near 0 |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    rows, hj_rows = [], []
    for n in (int(s) for s in args.sizes.split(",")):
        g = grid(n)
        load_block = _loadavg()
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
                        "times_s": times,
                        "peak_mb": peak_mb,
                        "max_rss_mb": _peak_rss_mb(),
                        "loadavg_before": load_block,
                        "v": v[0],
                    }
                )
        if n <= args.hj_max:
            load_hj = _loadavg()
            ours = [x for x in rows if x["n"] == n and x["fused"]]
            ref = next((x for x in ours if x["preset"] == T_HJ_PRESET), ours[0] if ours else None)
            again = None
            if ref is not None:  # solved again in turn with theirs: the ratio is of those pairs

                def again(g=g, target=target, preset=ref["preset"]):
                    backward_reachable_tube(g, Air3D(), target, 2.8, preset)

            r = hj_solve(n, args.repeats, again)
            if r is not None:
                r["loadavg_before"] = load_hj
                if ref is not None:
                    r["ours_preset"] = ref["preset"]
                    r["ours_wall_s"] = statistics.median(r["ours_times_s"])
                    r["ratio"] = r["wall_s"] / r["ours_wall_s"]
                    r["sign_agreement"] = float(np.mean((r["v"] < 0) == (ref["v"] < 0)))
                    r["max_abs_diff"] = float(np.abs(r["v"] - ref["v"]).max())
                print(
                    f"| {n}^3 | hj_reachability {r['accuracy']} | jax {r['jax']} "
                    f"| {r['wall_s']:.2f} (first call {r['first_call_s']:.1f}) | | {_peak_rss_mb():.0f} "
                    f"| {(r['v'] < 0).mean():.4f} | ratio {r.get('ratio', float('nan')):.2f}x against "
                    f"ours in turn ({r.get('ours_wall_s', float('nan')):.2f} s), "
                    f"sign agreement {r.get('sign_agreement', float('nan')):.4%}, "
                    f"max abs diff {r.get('max_abs_diff', float('nan')):.3f}, node gap {r['node_gap']:.1e} |",
                    flush=True,
                )  # fmt: skip
                hj_rows.append(r)
    checked = checks(rows) + hj_checks(rows, hj_rows)
    lines = [check_line(line, ok) for line, ok in checked]
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        strip = lambda r: {k: v for k, v in r.items() if k != "v"}  # noqa: E731
        with open(args.json, "w") as f:
            json.dump(
                {
                    "machine": {
                        "cpu": platform.processor() or platform.machine(),
                        "cpu_count": os.cpu_count(),
                        "loadavg_start": load_start,
                        "loadavg_end": _loadavg(),
                    },
                    "threads": threads.settings().as_dict(),
                    "options": vars(args),
                    "rows": [strip(r) for r in rows],
                    "hj_reachability": [strip(r) for r in hj_rows],
                    "checks": lines,
                },
                f,
                indent=2,
            )
            f.write("\n")
    print("\n## Checks\n")
    print("\n".join(lines))
    return exit_status(lines)


if __name__ == "__main__":
    sys.exit(main())
