"""Per-step cost of the safety decision layer: the step with `safety = "filter"` against the same
step with `safety = "off"`, for one swarm of N at constant density (issue 4's decision-layer target:
at most +50 %).

    .venv/bin/python benchmarks/safety_step.py --sizes 10,100,1000,10000

The target is checked at every N measured. Exit status: 0 when it holds at every N, 1 when it fails
at some N (one ``TARGET FAILED: ...`` line each on stderr).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

from swarmguard import build, load_scenario, step
from swarmguard.scenario import parse_scenario
from targets import check_line, exit_status  # benchmarks/ is the script's folder

#: the target: the filter adds at most this fraction to the step's median time
T_ADDED = 0.5


def params_for(n: int, safety: str):
    raw = load_scenario("single-swarm").model_dump()
    s = raw["swarms"][0]
    s["count"], s["spread"], s["safety"] = n, 60.0 * math.ceil(math.sqrt(n)), safety
    s["waypoints"] = [[1e6, 0.0, 100.0]]
    return build(parse_scenario(raw))


def median_step(state, params, repeats: int) -> float:
    for _ in range(3):
        state = step(state, params)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        state = step(state, params)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="10,100,1000,10000")
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args()
    print("| N | step, safety off [ms] | step, safety filter [ms] | added |")
    print("|---:|---:|---:|---:|")
    results = []
    for n in (int(v) for v in args.sizes.split(",")):
        reps = max(5, min(args.repeats, args.repeats * 1000 // n))
        off = median_step(*params_for(n, "off"), reps)
        on = median_step(*params_for(n, "filter"), reps)
        added = on / off - 1
        results.append((f"N={n:,}: the filter adds {100 * added:+.0f} % (at most "
                         f"{100 * T_ADDED:+.0f} %)", added <= T_ADDED))  # fmt: skip
        print(f"| {n:,} | {1e3 * off:.3f} | {1e3 * on:.3f} | {100 * added:+.0f} % |", flush=True)
    lines = [check_line(line, ok) for line, ok in results]
    print("\n## Checks\n")
    print("\n".join(lines))
    return exit_status(lines)


if __name__ == "__main__":
    sys.exit(main())
