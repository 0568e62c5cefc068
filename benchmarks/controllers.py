"""Decision time per cycle of every controller, on the same states, at N = 10, 100 and 1,000.

Run from the repository root::

    .venv/bin/python benchmarks/controllers.py                 # N = 10, 100, 1000
    .venv/bin/python benchmarks/controllers.py --sizes 10,100 --repeats 30

For each N, one state: N single-UAV swarms on a circle of radius max(600, 60 N / 2π) m flown
``--lead`` seconds toward their antipodes by the rules (the super-conflict of
``experiments/baselines.py``, part way in). From that same state every controller decides
``--repeats`` times (the state is not advanced, so each decision sees the same picture):

- ``rules+hji/member``: the rules' decision with the HJI filter (``simulate.step``'s clock);
- ``orca``, ``mvp``, ``cbf``: the rules' decision (safety off) plus the peer layer
  (``controller.command``);
- ``mpc-distributed``: one re-plan (``controller.command`` at a re-plan step), at N <= 100 only
  (at N = 1,000 one re-plan takes minutes; reported NOT MEASURED).

Prints the medians (ms) side by side with the rules' own decision as the reference column. No
target is asserted: the numbers go to docs/results.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

from swarmguard import build, step
from swarmguard.controllers import from_scenario
from swarmguard.experiments.baselines import scenario_for, super_conflict
from swarmguard.neighbors import mates_and_threats
from swarmguard.waypoints import route

METHODS = ("rules+hji/member", "orca", "mvp", "cbf", "mpc")


def _state(method: str, n: int, lead: float):
    raw = super_conflict(n, seed=0)
    raw["simulation"]["duration"] = lead + 1.0
    sc = scenario_for(raw, method)
    state, params = build(sc)
    for _ in range(round(lead / sc.simulation.dt)):
        state = step(state, params)  # the rules fly (same starts, same lead for every method)
    return sc, state, params


def measure(method: str, n: int, repeats: int, lead: float) -> float:
    """Median decision time [ms] of ``method`` at ``n`` UAVs."""
    sc, state, params = _state(method, n, lead)
    ctrl = from_scenario(sc, state, params)
    times = []
    for _ in range(repeats + 1):  # the first call warms up
        clock: list[float] = []
        if ctrl is None:
            step(state, params, clock=clock)
            times.append(clock[0])
        elif getattr(ctrl, "uses_rules", False):
            ctrl.cycle_times.clear()
            step(state, params, controller=ctrl, clock=clock)
            times.append(clock[0] + ctrl.cycle_times[-1])
        else:  # the MPC re-plans when state.step is a multiple of its period
            mates, threats = mates_and_threats(
                state.pos, state.swarm, params.detection, params.max_neighbors
            )
            _, target = route(
                state.pos, state.swarm, state.waypoint, params.waypoints, params.waypoint_first,
                params.waypoint_last, params.route_origin, params.lookahead, params.capture_radius,
                params.n_swarms,
            )  # fmt: skip
            t0 = time.perf_counter()
            ctrl.command(dataclasses.replace(state, step=0), params, target, mates, threats)
            times.append(time.perf_counter() - t0)
    return float(np.median(times[1:]) * 1e3)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="10,100,1000")
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--lead", type=float, default=10.0, help="seconds the rules fly first")
    p.add_argument("--max-n-mpc", type=int, default=100)
    args = p.parse_args(argv)
    try:
        sizes = [int(v) for v in args.sizes.split(",") if v.strip()]
    except ValueError:
        print(f"--sizes: expected comma-separated integers, got {args.sizes!r}", file=sys.stderr)
        return 2
    print("| N | " + " | ".join(f"{m} [ms]" for m in METHODS) + " |")
    print("|---|" + "---|" * len(METHODS))
    for n in sizes:
        cells = []
        for m in METHODS:
            if m == "mpc" and n > args.max_n_mpc:
                cells.append("NOT MEASURED")
                continue
            reps = min(args.repeats, 3) if m == "mpc" else args.repeats
            cells.append(f"{measure(m, n, reps, args.lead):.3f}")
        print(f"| {n} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
