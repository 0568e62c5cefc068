"""The small-N step's fused paths against the multi-call step, interleaved step by step (issue 15).

    .venv/bin/python benchmarks/fused_step.py            # N = 10, 100, 1,000; ~30 s
    .venv/bin/python benchmarks/fused_step.py --parts    # and where an N = 10 step's time goes

benchmarks/step.py's workload. Each round steps three times, one per setting, so a change of
load hits all three: ``one call`` (the default: ``simulate.SMALL_STEP``, the whole step as one
compiled call for one swarm of N <= 96, and ``FUSED_RULES``), ``fused rules``
(``SMALL_STEP`` off: the rules and the blend as one call, the rest call by call) and
``multi-call`` (both off). Medians in ms. ``--parts``: medians of 20,000 calls of each part of
an N = 10 step on one state (the input check, the one compiled call, the new state record, the
whole step) and of an empty compiled function's dispatch with 1 and 34 arguments. No target (a
study): exits 0.
"""

from __future__ import annotations

import argparse
import importlib
import os
import time

import numpy as np

import swarmguard as sg
from step import _build, _sizes
from swarmguard.state import _record

SETTINGS = {"one call": (True, True), "fused rules": (False, True), "multi-call": (False, False)}


def _median_us(fn, calls: int = 20_000) -> float:
    t = np.empty(calls)
    for c in range(calls):
        t0 = time.perf_counter()
        fn()
        t[c] = time.perf_counter() - t0
    return float(np.median(t)) * 1e6


def parts(sim) -> None:
    """Where an N = 10 step's time goes (see module)."""
    import numba

    state, params = _build(10)
    for _ in range(50):
        state = sg.step(state, params)
    _want, decision, dt, route_args, silent, k, planar = sim._small_plan(params)
    args = (
        state.pos, state.swarm, params.detection, k, state.waypoint, *route_args, state.speed,
        state.psi, state.gamma, state.partner, decision.min_interval, params.collision_radius,
        params.evasion, params.gamma_max, decision.common, silent, decision.weights,
        params.k_psi, params.k_gamma, params.psi_rate_max, params.gamma_rate_max, dt, planar,
    )  # fmt: skip
    one = numba.njit(lambda a: 0)
    many = numba.njit(lambda *a: 0)
    one(state.psi)
    many(*args)
    fields = {f: getattr(state, f) for f in ("pos", "psi", "gamma", "speed", "swarm")}
    rows_out = {
        "step (`swarmguard.step`)": lambda: sg.step(state, params),
        "full input check (`check_inputs`; the step's is inside the call)": lambda: (
            sim.check_inputs(state, params)
        ),
        f"the one compiled call (`_small_step`, {len(args)} arguments)": lambda: sim._small_step(
            *args
        ),
        "new state record (`state._record`, 13 fields)": lambda: _record(
            0.0,
            1,
            state.pos,
            state.psi,
            state.gamma,
            state.speed,
            state.swarm,
            state.waypoint,
            state.partner,
            None,
            None,
            None,
            None,
        ),
        "new state record (`SwarmState(...)`)": lambda: sg.SwarmState(
            t=0.0,
            step=1,
            waypoint=state.waypoint,
            partner=state.partner,
            mode=None,
            safety=None,
            knn_truncated=None,
            off_table=None,
            **fields,
        ),
        "an empty compiled function, 1 argument": lambda: one(state.psi),
        f"an empty compiled function, {len(args)} arguments": lambda: many(*args),
    }
    print("\n| N = 10, one thread | median µs |\n|---|---:|")
    for name, fn in rows_out.items():
        print(f"| {name} | {_median_us(fn):.2f} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=_sizes, default=[10, 100, 1_000])
    ap.add_argument("--repeats", type=int, default=2000, help="steps per setting at N < 1,000")
    ap.add_argument("--parts", action="store_true", help="also the parts of an N = 10 step")
    args = ap.parse_args(argv)
    sim = importlib.import_module("swarmguard.simulate")
    print(f"load before: {[round(x, 2) for x in os.getloadavg()]}; {sg.threads.settings()}")
    print("\n| N | " + " ms | ".join(SETTINGS) + " ms |\n|---:|---:|---:|---:|")
    for n in args.sizes:
        state, params = _build(n)
        for _ in range(5):
            state = sg.step(state, params)
        times: dict[str, list[float]] = {key: [] for key in SETTINGS}
        for _ in range(max(50, args.repeats if n < 1000 else args.repeats * 300 // n)):
            for key, (small, fused) in SETTINGS.items():
                sim.SMALL_STEP, sim.FUSED_RULES = small, fused
                t0 = time.perf_counter()
                state = sg.step(state, params)
                times[key].append(time.perf_counter() - t0)
        sim.SMALL_STEP = sim.FUSED_RULES = True
        med = [float(np.median(times[key])) * 1e3 for key in SETTINGS]
        print(f"| {n:,} | " + " | ".join(f"{m:.4f}" for m in med) + " |")
    if args.parts:
        parts(sim)
    print(f"load after: {[round(x, 2) for x in os.getloadavg()]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
