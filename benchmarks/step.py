"""Time per simulator step, compiled (Numba) vs reference (NumPy + cKDTree), for growing swarms.

Run from the repository root::

    .venv/bin/python benchmarks/step.py                      # N = 10 ... 100,000, both backends
    .venv/bin/python benchmarks/step.py --sizes 10,1000 --repeats 100 --json results/step.json

For each N one swarm of the built-in ``single-swarm`` scenario (planar, default rules and
distances) is scaled to N UAVs at a constant density (start spacing ~``SPACING`` m, spread =
SPACING * ceil(sqrt(N))) and sent to a waypoint far east, so every rule including homing is
active. Each N runs in a fresh subprocess (see benchmarks/README.md for why): warm-up steps (the
first one loads or compiles the Numba kernels), then timed steps ``state = step(state, params)``
for the compiled backend, a short tracemalloc pass for its peak allocations, the process max RSS,
and then the same timed loop for the reference backend. The script prints a Markdown table and
PASS/FAIL/SKIP checks against the performance targets. Exit status: 0 when no check fails (a check
whose N was not measured is skipped), 1 when a target fails (one ``TARGET FAILED: ...`` line per
failed check on stderr; ``TARGET NOT MEASURED: ...`` for a skipped one, see targets.py) or a worker
crashes, 2 on bad options.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import resource
import subprocess
import sys
import time
import tracemalloc

import numpy as np

from targets import exit_status  # benchmarks/ is the script's folder

#: start spacing of the lattice the scenario scatters the UAVs on [m]
SPACING = 60.0
DEFAULT_SIZES = (10, 100, 1_000, 10_000, 100_000)
DEFAULT_REPEATS = 500
MIN_REPEATS = 7
#: timed steps = max(MIN_REPEATS, min(repeats, repeats * REPEAT_SCALE_N // N))
REPEAT_SCALE_N = 1_000
TRACE_STEPS = 5
MIB = 2.0**20
_MARK = "@@STEP-BENCH-RESULT@@ "

# targets
T_SMALL_N, T_SMALL_MS = 10, 0.1
#: issue 15 raised the speed-up over the NumPy + cKDTree reference at 100,000 from 2x to 5x
T_BIG_N, T_SPEEDUP, T_PEAK_MIB = 100_000, 5.0, 1024.0
T_GROW_LO, T_GROW_HI, T_GROW_SLACK = 10_000, 100_000, 1.25
#: issue 15: N = 1,000,000 within 11x the time of N = 100,000, under 2 GB (max RSS)
T_MILLION_N, T_MILLION_RATIO, T_MILLION_MIB = 1_000_000, 11.0, 2048.0
#: the growth ratio is also timed paired, in one process: GROWTH_PAIRS rounds, each
#: GROWTH_SMALL_STEPS steps at 100,000 then one at 1,000,000 (see _growth_worker)
DEFAULT_GROWTH_PAIRS, GROWTH_SMALL_STEPS = 15, 3
#: the reference backend is timed up to this N (a cKDTree step at 1,000,000 takes ~10 s)
DEFAULT_REFERENCE_MAX = 100_000


def repeats_for(n: int, repeats: int) -> int:
    """Timed steps at size ``n``: ``repeats`` up to N = 1,000, then fewer (~1/N), at least 7."""
    return max(MIN_REPEATS, min(repeats, repeats * REPEAT_SCALE_N // max(n, 1)))


def _max_rss_mib() -> float:
    """This process's peak resident set size so far (Linux reports ru_maxrss in KiB)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (MIB if sys.platform == "darwin" else 1024.0)


def _stats(times_s: list[float]) -> dict:
    t = np.asarray(times_s) * 1e3
    q25, q50, q75 = np.percentile(t, [25, 50, 75])
    return {
        "steps": int(t.size),
        "median_ms": float(q50),
        "q25_ms": float(q25),
        "q75_ms": float(q75),
        "iqr_ms": float(q75 - q25),
        "min_ms": float(t.min()),
        "max_ms": float(t.max()),
    }


def _build(n: int):
    import swarmguard as sg
    from swarmguard.scenario import parse_scenario

    raw = sg.load_scenario("single-swarm").model_dump()
    swarm = raw["swarms"][0]
    spread = SPACING * math.ceil(math.sqrt(n))
    cx, cy, cz = swarm["center"]
    swarm["count"] = n
    swarm["spread"] = spread
    # far east, well outside the swarm: homing stays active for the whole run
    swarm["waypoints"] = [[cx + 100_000.0 + 10.0 * spread, cy, cz]]
    return sg.build(parse_scenario(raw))


def _time_steps(state, params, backend: str, warmup: int, steps: int):
    from swarmguard import step

    for _ in range(warmup):
        state = step(state, params, backend=backend)
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        state = step(state, params, backend=backend)
        times.append(time.perf_counter() - t0)
    return state, times


def worker(n: int, repeats: int, warmup: int, reference_max: int = DEFAULT_REFERENCE_MAX) -> dict:
    """Measure one N (meant to run in its own process). Returns a JSON-ready record."""
    import numba

    from swarmguard import step, threads

    rss_import = _max_rss_mib()
    load_before = _loadavg()
    state0, params = _build(n)
    steps = repeats_for(n, repeats)

    # the first call loads (or compiles) the kernels: time it apart, it is not a step cost
    t0 = time.perf_counter()
    first_c = step(state0, params, backend="compiled")
    first_call_ms = (time.perf_counter() - t0) * 1e3
    rss_warm = _max_rss_mib()
    # above the work threshold on 2+ threads the tuner's first trial (its 2 x trial steps,
    # serial and parallel alternating) would be most of the timed steps at large N (7 at
    # 100,000): warm up through it and time what it chose (as threads.py does)
    trial = _trial_steps(n, params)
    state, c_times = _time_steps(first_c, params, "compiled", max(warmup - 1, 0) + trial, steps)

    # peak Python/NumPy allocations over a few more steps (tracing slows small-N steps, so it is
    # kept out of the timed loop); the first traced step's input state was allocated untraced
    tracemalloc.start()
    tracemalloc.reset_peak()
    for _ in range(min(TRACE_STEPS, steps)):
        state = step(state, params, backend="compiled")
    peak_bytes = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    rss_compiled = _max_rss_mib()

    ref_stats, speedup, diff_pos = None, None, None
    if n <= reference_max:
        first_r = step(state0, params, backend="reference")
        # same input, both backends: a sanity check that they compute the same step
        diff_pos = float(np.max(np.abs(first_c.pos - first_r.pos))) if n else 0.0
        _, r_times = _time_steps(first_r, params, "reference", max(warmup - 1, 0), steps)
        ref_stats, speedup = _stats(r_times), float(np.median(r_times) / np.median(c_times))

    return {
        "n": n,
        "compiled": _stats(c_times),
        "reference": ref_stats,
        "speedup": speedup,
        "loadavg_before": load_before,
        "thread_settings": threads.settings().as_dict(),
        "first_call_ms": first_call_ms,
        "tuner_trial_steps_warmed_up": trial,
        "tuner_choices": {f"{k[0]}t/2^{k[1]}": v for k, v in threads.TUNER.choices().items()},
        "tracemalloc_peak_mib": peak_bytes / MIB,
        "max_rss_mib": rss_compiled,
        "rss_after_import_mib": rss_import,
        "rss_after_first_step_mib": rss_warm,
        "max_abs_pos_diff_first_step_m": diff_pos,
        "numba_threads": int(numba.get_num_threads()),
        "threading_layer": _threading_layer(numba),
    }


def _trial_steps(n: int, params) -> int:
    """Steps the thread tuner's first trial takes at size ``n`` (0 below its work threshold)."""
    from swarmguard import threads

    if (
        threads.STATE.tune and threads.get_threads() > 1
        and n * (int(params.max_neighbors) + 4) >= threads.STATE.min_work
    ):  # fmt: skip
        return 2 * threads.TUNER.trial
    return 0


def _warm(state, params, n: int, warmup: int):
    """Warm-up steps at size ``n``, through the thread tuner's first trial (see ``worker``)."""
    from swarmguard import step

    for _ in range(warmup + _trial_steps(n, params)):
        state = step(state, params, backend="compiled")
    return state


def growth_worker(small: int, big: int, pairs: int, warmup: int) -> dict:
    """The growth ratio t(big)/t(small), timed pair by pair in one process.

    The VM's speed drifts by 10-25 % within a minute, and the per-N workers time 100,000 and
    1,000,000 minutes apart, so their ratio carries that drift. Here each round times
    ``GROWTH_SMALL_STEPS`` steps at ``small`` and then one step at ``big``, back to back; the
    round's ratio is the big step over the median small step, and the result is the median of the
    rounds' ratios (as farm-bench pairs its commands). Both states live in the process, so its
    RSS is not the million-UAV figure (that one comes from the per-N worker).
    """
    from swarmguard import step, threads

    load_before = _loadavg()
    s_small, p_small = _build(small)
    s_big, p_big = _build(big)
    s_small = _warm(s_small, p_small, small, warmup)
    s_big = _warm(s_big, p_big, big, warmup)
    rounds = []
    for _ in range(pairs):
        ts = []
        for _ in range(GROWTH_SMALL_STEPS):
            t0 = time.perf_counter()
            s_small = step(s_small, p_small, backend="compiled")
            ts.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        s_big = step(s_big, p_big, backend="compiled")
        tb = time.perf_counter() - t0
        rounds.append({"small_ms": float(np.median(ts)) * 1e3, "big_ms": tb * 1e3})
    ratios = [r["big_ms"] / r["small_ms"] for r in rounds]
    q25, q50, q75 = np.percentile(ratios, [25, 50, 75])
    return {
        "small_n": small,
        "big_n": big,
        "pairs": pairs,
        "small_steps_per_round": GROWTH_SMALL_STEPS,
        "rounds": rounds,
        "ratio_median": float(q50),
        "ratio_q25": float(q25),
        "ratio_q75": float(q75),
        "small_median_ms": float(np.median([r["small_ms"] for r in rounds])),
        "big_median_ms": float(np.median([r["big_ms"] for r in rounds])),
        "loadavg_before": load_before,
        "thread_settings": threads.settings().as_dict(),
    }


def _threading_layer(numba) -> str | None:
    """Numba's threading layer, or None if no parallel kernel has run in this process."""
    try:
        return str(numba.threading_layer())
    except ValueError:
        return None


def _run_worker(n: int, args: argparse.Namespace, role: str = "--worker") -> dict:
    cmd = [
        sys.executable,
        os.path.abspath(__file__),
        role,
        str(n),
        "--growth-pairs",
        str(args.growth_pairs),
        "--repeats",
        str(args.repeats),
        "--warmup",
        str(args.warmup),
        "--reference-max",
        str(args.reference_max),
    ]
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, check=False)
    if proc.returncode != 0:
        sys.stdout.write(proc.stdout)
        raise SystemExit(f"worker for N={n} failed with exit status {proc.returncode}")
    for line in proc.stdout.splitlines():
        if line.startswith(_MARK):
            return json.loads(line[len(_MARK) :])
    raise SystemExit(f"worker for N={n} printed no result:\n{proc.stdout}")


def _cpu_model() -> str:
    name = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    name = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return name or platform.machine()


def _git_revision() -> str:
    """Commit of the checkout being measured, ``+dirty`` if it has uncommitted changes."""
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True, text=True
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
        )
    except OSError:
        return "unknown"
    if rev.returncode != 0:
        return "unknown"
    return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def machine_info() -> dict:
    import numba
    import scipy

    u = platform.uname()
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return {
        "date": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
        "cpu": _cpu_model(),
        "uname": f"{u.system} {u.release} {u.machine} ({u.node})",
        "cpu_count": os.cpu_count(),
        "cpus_usable": usable,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
        "numba_threads": int(numba.get_num_threads()),
        "loadavg_start": _loadavg(),
        "git": _git_revision(),
    }


def _loadavg() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def _check(name: str, ok: bool | None, detail: str) -> dict:
    verdict = "SKIP" if ok is None else ("PASS" if ok else "FAIL")
    return {"check": name, "result": verdict, "detail": detail}


def checks(by_n: dict[int, dict], growth: dict | None = None) -> list[dict]:
    """PASS/FAIL/SKIP rows for the targets. ``growth`` is ``growth_worker``'s record, or None.

    The million-UAV ratio is checked on the paired timing when there is one (the per-N workers'
    ratio, timed minutes apart, is given beside it), else on the per-N medians.
    """
    out = []
    r = by_n.get(T_SMALL_N)
    name = f"N={T_SMALL_N:,} compiled < {T_SMALL_MS} ms/step"
    if r is None:
        out.append(_check(name, None, f"N={T_SMALL_N} not measured"))
    else:
        t = r["compiled"]["median_ms"]
        out.append(_check(name, t < T_SMALL_MS, f"median {t:.4f} ms"))

    r = by_n.get(T_BIG_N)
    name = f"N={T_BIG_N:,} compiled >= {T_SPEEDUP:g}x faster than reference"
    if r is None or r["speedup"] is None:
        out.append(_check(name, None, f"N={T_BIG_N} not measured"))
    else:
        c, ref = r["compiled"]["median_ms"], r["reference"]["median_ms"]
        out.append(
            _check(name, r["speedup"] >= T_SPEEDUP, f"{ref:.1f} / {c:.1f} ms = {r['speedup']:.2f}x")
        )

    name = f"N={T_BIG_N:,} compiled peak memory < 1 GB"
    if r is None:
        out.append(_check(name, None, f"N={T_BIG_N} not measured"))
    else:
        tm, rss = r["tracemalloc_peak_mib"], r["max_rss_mib"]
        out.append(
            _check(
                name,
                tm < T_PEAK_MIB and rss < T_PEAK_MIB,
                f"tracemalloc peak {tm:.1f} MB, process max RSS {rss:.1f} MB (both < 1024 MB)",
            )
        )

    lo, hi = by_n.get(T_GROW_LO), by_n.get(T_GROW_HI)
    bound = T_GROW_SLACK * (T_GROW_HI * math.log(T_GROW_HI)) / (T_GROW_LO * math.log(T_GROW_LO))
    name = f"compiled growth {T_GROW_LO:,} -> {T_GROW_HI:,} no faster than N log N"
    if lo is None or hi is None:
        out.append(_check(name, None, f"N={T_GROW_LO} and N={T_GROW_HI} both needed"))
    else:
        ratio = hi["compiled"]["median_ms"] / lo["compiled"]["median_ms"]
        out.append(
            _check(
                name,
                ratio <= bound,
                f"t({T_GROW_HI:.0e})/t({T_GROW_LO:.0e}) = {ratio:.2f} <= {bound:.2f} "
                f"(1.25 x N log N ratio {bound / T_GROW_SLACK:.2f})",
            )
        )
    hi, big = by_n.get(T_GROW_HI), by_n.get(T_MILLION_N)
    name = f"N={T_MILLION_N:,} within {T_MILLION_RATIO:g}x the time of N={T_GROW_HI:,}"
    if hi is None or big is None:
        out.append(_check(name, None, f"N={T_GROW_HI} and N={T_MILLION_N} both needed"))
    else:
        ratio = big["compiled"]["median_ms"] / hi["compiled"]["median_ms"]
        apart = (
            f"{big['compiled']['median_ms']:.0f} / {hi['compiled']['median_ms']:.1f} ms "
            f"= {ratio:.2f}x"
        )
        if growth is not None:
            ratio = growth["ratio_median"]
            apart = (
                f"paired median {ratio:.2f}x (IQR {growth['ratio_q25']:.2f}-"
                f"{growth['ratio_q75']:.2f}) over {growth['pairs']} rounds; timed apart {apart}"
            )
        out.append(_check(name, ratio <= T_MILLION_RATIO, apart))
    name = f"N={T_MILLION_N:,} compiled max RSS < 2 GB"
    if big is None:
        out.append(_check(name, None, f"N={T_MILLION_N} not measured"))
    else:
        rss = big["max_rss_mib"]
        out.append(_check(name, rss < T_MILLION_MIB, f"process max RSS {rss:.0f} MB"))
    return out


def _fmt(v: float) -> str:
    return f"{v:.4f}" if v < 1 else (f"{v:.3f}" if v < 100 else f"{v:.1f}")


def report(
    info: dict, results: list[dict], check_rows: list[dict], args, growth: dict | None = None
) -> str:
    layers = sorted({r["threading_layer"] for r in results if r["threading_layer"]})
    layer = ", ".join(layers) or "none used"
    lines = [
        "# swarmguard step benchmark",
        "",
        f"- date: {info['date']}; swarmguard checkout {info['git']}",
        f"- machine: {info['cpu']}; {info['uname']}",
        f"- CPUs: {info['cpu_count']} ({info['cpus_usable']} usable); numba threads: "
        f"{info['numba_threads']} (threading layer {layer})",
        f"- python {info['python']}, numpy {info['numpy']}, scipy {info['scipy']}, "
        f"numba {info['numba']}",
        f"- load average (1/5/15 min) at start: {info['loadavg_start']}, at end: "
        f"{info['loadavg_end']} (other processes on the machine distort the timings)",
        f"- scenario: single-swarm, planar, default rules, spacing {SPACING:g} m, "
        f"spread = {SPACING:g}*ceil(sqrt(N)), far waypoint; warm-up {args.warmup} steps, "
        f"{'fresh subprocess per N' if not args.in_process else 'one process (RSS cumulative)'}",
        "",
        "| N | compiled median ms | IQR | reference median ms | IQR | speed-up | peak MB "
        "| max RSS MB | steps |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        c, ref = r["compiled"], r["reference"]
        if ref is None:  # above --reference-max
            ref = {"median_ms": float("nan"), "iqr_ms": float("nan")}
        sp = float("nan") if r["speedup"] is None else r["speedup"]
        lines.append(
            f"| {r['n']:,} | {_fmt(c['median_ms'])} | {_fmt(c['iqr_ms'])} "
            f"| {_fmt(ref['median_ms'])} | {_fmt(ref['iqr_ms'])} | {sp:.2f} "
            f"| {r['tracemalloc_peak_mib']:.2f} | {r['max_rss_mib']:.0f} | {c['steps']} |"
        )
    lines += [
        "",
        "IQR = 75th - 25th percentile of the per-step times. peak MB = tracemalloc peak of "
        "Python/NumPy allocations over "
        f"{TRACE_STEPS} compiled steps (MB = 2^20 bytes); max RSS MB = process peak RSS after "
        "the compiled runs (includes the interpreter, NumPy/SciPy/Numba/LLVM).",
        "",
        "Per N: first compiled call (kernel load/compile), RSS right after imports, and the "
        "largest |pos| difference between the two backends after one step from the same state:",
        "",
    ]
    for r in results:
        lines.append(
            f"- N={r['n']:,}: first call {r['first_call_ms']:.1f} ms, RSS after imports "
            f"{r['rss_after_import_mib']:.0f} MB, after first step "
            f"{r['rss_after_first_step_mib']:.0f} MB, "
            f"|Δpos| {r['max_abs_pos_diff_first_step_m'] or 0.0:.2e} m, load before "
            f"{r['loadavg_before']}, threads {r['thread_settings']['threads']} "
            f"({r['thread_settings']['layer_loaded']})"
        )
    if growth is not None:
        lines += [
            "",
            f"Paired growth ({growth['pairs']} rounds in one process, each "
            f"{growth['small_steps_per_round']} steps at N={growth['small_n']:,} then one at "
            f"N={growth['big_n']:,}; load before {growth['loadavg_before']}): median step "
            f"{growth['small_median_ms']:.1f} ms and {growth['big_median_ms']:.0f} ms, ratio "
            f"median {growth['ratio_median']:.2f}x (IQR {growth['ratio_q25']:.2f}-"
            f"{growth['ratio_q75']:.2f}).",
        ]
    lines += ["", "## Checks", "", *_lines(check_rows)]
    return "\n".join(lines)


def _sizes(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        part = part.strip().replace("_", "")
        if not part:
            continue
        v = float(part)
        if v < 1 or v != int(v):
            raise argparse.ArgumentTypeError(f"expected positive integer sizes, got {part!r}")
        out.append(int(v))
    if not out:
        raise argparse.ArgumentTypeError("expected at least one size")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--sizes",
        type=_sizes,
        default=list(DEFAULT_SIZES),
        help="comma-separated swarm sizes (default: 10,100,1000,10000,100000)",
    )
    ap.add_argument(
        "--repeats",
        type=int,
        default=DEFAULT_REPEATS,
        help=f"timed steps per backend up to N={REPEAT_SCALE_N:,}; larger N use "
        f"max({MIN_REPEATS}, repeats*{REPEAT_SCALE_N}//N) (default {DEFAULT_REPEATS})",
    )
    ap.add_argument(
        "--warmup", type=int, default=3, help="untimed steps per backend and N (default 3, >= 1)"
    )
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON to PATH")
    ap.add_argument(
        "--in-process",
        action="store_true",
        help="measure every N in this process (faster start; max RSS is then cumulative)",
    )
    ap.add_argument(
        "--reference-max",
        type=int,
        default=DEFAULT_REFERENCE_MAX,
        help=f"time the reference backend up to this N (default {DEFAULT_REFERENCE_MAX:,})",
    )
    ap.add_argument(
        "--growth-pairs",
        type=int,
        default=DEFAULT_GROWTH_PAIRS,
        help=f"when N={T_GROW_HI:,} and N={T_MILLION_N:,} are both measured, also time their "
        f"ratio pair by pair in one process over this many rounds (default "
        f"{DEFAULT_GROWTH_PAIRS}; 0 = off)",
    )
    ap.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--growth-worker", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.warmup < 1:
        ap.error("--repeats and --warmup must be >= 1")
    if args.growth_pairs < 0:
        ap.error("--growth-pairs must be >= 0")

    if args.worker is not None:
        rec = worker(args.worker, args.repeats, args.warmup, args.reference_max)
        print(_MARK + json.dumps(rec), flush=True)
        return 0
    if args.growth_worker is not None:
        rec = growth_worker(T_GROW_HI, args.growth_worker, args.growth_pairs, args.warmup)
        print(_MARK + json.dumps(rec), flush=True)
        return 0

    info = machine_info()
    results = []
    for n in args.sizes:
        print(f"measuring N={n:,} ...", file=sys.stderr, flush=True)
        if args.in_process:
            results.append(worker(n, args.repeats, args.warmup, args.reference_max))
        else:
            results.append(_run_worker(n, args))
    growth = None
    if args.growth_pairs and {T_GROW_HI, T_MILLION_N} <= set(args.sizes):
        print(f"timing N={T_GROW_HI:,} and N={T_MILLION_N:,} pair by pair ...", file=sys.stderr)
        if args.in_process:
            growth = growth_worker(T_GROW_HI, T_MILLION_N, args.growth_pairs, args.warmup)
        else:
            growth = _run_worker(T_MILLION_N, args, role="--growth-worker")
    info["loadavg_end"] = _loadavg()
    check_rows = checks({r["n"]: r for r in results}, growth)
    print(report(info, results, check_rows, args, growth))
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(
                {
                    "machine": info,
                    "options": {
                        "sizes": args.sizes,
                        "repeats": args.repeats,
                        "warmup": args.warmup,
                        "in_process": args.in_process,
                        "growth_pairs": args.growth_pairs,
                        "spacing_m": SPACING,
                        "trace_steps": TRACE_STEPS,
                    },
                    "results": results,
                    "growth_paired": growth,
                    "checks": check_rows,
                },
                f,
                indent=2,
            )
            f.write("\n")
    return exit_status(_lines(check_rows))


def _lines(check_rows: list[dict]) -> list[str]:
    return [f"- {row['result']}: {row['check']}: {row['detail']}" for row in check_rows]


if __name__ == "__main__":
    raise SystemExit(main())
