"""Why the rules + HJI lose a pair or stall in `experiment baselines` (issue 12): traces, by hand.

Run by hand (not in the suite)::

    # the first pairs that come inside 10 m in the super-conflict, with each side's view
    .venv/bin/python benchmarks/nmac_trace.py super --n 64 --method rules+hji/overall \
        --safety-radius 10 --max-neighbors 12
    # the closest pair of two swarms of a generated family, every 2 s (a pair held side by side)
    .venv/bin/python benchmarks/nmac_trace.py lock --family converging --method rules+hji/member \
        --safety-radius 10 --speed-classes 0.1 --swarms 10,11 --bands

``super``: flies the benchmark's super-conflict of ``--n`` UAVs (or, with ``--family``, the packed
world of ``--n`` encounters of a generated family) step by step and, for each of the
first ``--pairs`` pairs that come closer than ``--threshold`` [m], prints the last 4 s of the pair
every 0.25 s: the distance, both headings, and for each UAV the pair's value V on its table and
class (``not sensed``: the pair is not among the UAV's ``max_neighbors`` nearest), how many of
the UAV's pairs acted (conflict or emergency) and how many were emergencies.

``lock``: flies the benchmark's packed world of ``--family`` (3 encounters, seed 0) and prints,
every 2 s from 40 s to 130 s, the closest pair between swarms ``--swarms`` A,B: distance,
headings, the relative state in A's frame, V and C on each side's table, their classes. With
``--bands`` every spec takes its speed class's band table, as before a class of one airframe pair
kept its exact table (``scenario.world._share``).
"""

from __future__ import annotations

import argparse
import collections

import numpy as np
from scipy.spatial import cKDTree

from swarmguard.experiments import baselines as bl
from swarmguard.reach.interpolate import interpolate
from swarmguard.safety.filter import TableSet, _pair_terms, relative_states
from swarmguard.scenario import build
from swarmguard.simulate import step


def _nearest(state, k):
    # the k nearest other UAVs within the default detection distance (500 m), as sensed
    d, idx = cKDTree(state.pos[:, :2]).query(state.pos[:, :2], k=min(k + 1, state.n))
    return np.where(d[:, 1:] < 500.0, idx[:, 1:], -1)


def trace_super(args) -> None:
    raw = bl.super_conflict(args.n, 0)
    if args.family is not None:  # the packed world of a generated family instead
        (case,) = bl._cases((), (args.family,), args.n, (), 0, None)
        raw = case[2]
    if args.max_neighbors is not None:
        raw["simulation"]["max_neighbors"] = args.max_neighbors
    sc = bl.scenario_for(raw, args.method, args.safety_radius)
    state, params = build(sc)
    tset = TableSet.of(params.safety_tables)
    k = int(params.max_neighbors)
    what = f"super-conflict N = {args.n}" if args.family is None else f"{args.family} x {args.n}"
    print(f"{what}, {args.method}, protected {args.safety_radius} m, k = {k}")
    hist = collections.deque(maxlen=round(4.0 / params.dt))
    seen, steps = set(), round(sc.simulation.duration / sc.simulation.dt)
    for _ in range(steps):
        hist.append(state)
        state = step(state, params)
        for i, j in cKDTree(state.pos[:, :2]).query_pairs(args.threshold, output_type="ndarray"):
            if (i, j) in seen:
                continue
            seen.add((i, j))
            d = np.linalg.norm(state.pos[i, :2] - state.pos[j, :2])
            kind = ["intruder" if params.scripted[u] else f"swarm {state.swarm[u]}" for u in (i, j)]
            print(f"=== pair {i} ({kind[0]}), {j} ({kind[1]}) at t = {state.t:.2f} s, {d:.2f} m")
            for s in [*list(hist)[::5], state]:
                nbr = _nearest(s, k)
                cls, v, _ = _pair_terms(tset, s.pos, s.psi, nbr, params.safety_airframe, params.dt)
                cls, v = cls.reshape(nbr.shape), np.asarray(v).reshape(nbr.shape)

                def side(a, b, nbr=nbr, cls=cls, v=v):
                    q = np.flatnonzero(nbr[a] == b)
                    own = f"V {v[a, q[0]]:+6.2f} class {cls[a, q[0]]}" if q.size else "not sensed"
                    return f"{own}, acting {(cls[a] >= 1).sum()}, emergency {(cls[a] == 2).sum()}"

                d = np.linalg.norm(s.pos[i, :2] - s.pos[j, :2])
                print(f"  t {s.t:6.2f}  d {d:6.2f}  psi {np.degrees(s.psi[i]):7.1f} "
                      f"{np.degrees(s.psi[j]):7.1f} | {side(i, j)} | {side(j, i)}")  # fmt: skip
        if len(seen) >= args.pairs:
            return
    print("no more pairs within the threshold")


def trace_lock(args) -> None:
    (case,) = [c for c in bl._cases((), (args.family,), 3, (), 0, None)]
    raw = case[2]
    raw["simulation"]["safety_speed_classes"] = args.speed_classes
    if args.bands:
        from swarmguard.safety.tables import classed
        from swarmguard.scenario import world

        world._share = lambda specs, w: {k: classed(v, w) for k, v in specs.items()}
    sc = bl.scenario_for(raw, args.method, args.safety_radius)
    state, params = build(sc)
    tset = TableSet.of(params.safety_tables)
    ga, gb = (int(x) for x in args.swarms.split(","))
    a, b = np.flatnonzero(state.swarm == ga), np.flatnonzero(state.swarm == gb)
    print(f"{args.family}, {args.method}, protected {args.safety_radius} m, "
          f"speed classes {args.speed_classes}: swarms {ga} and {gb}")  # fmt: skip
    for _ in range(round(130.0 / params.dt)):
        state = step(state, params)
        if state.step % round(2.0 / params.dt) or state.t < 40.0:
            continue
        d = np.linalg.norm(state.pos[a, None, :2] - state.pos[None, b, :2], axis=2)
        ia, ib = np.unravel_index(d.argmin(), d.shape)
        i, j = int(a[ia]), int(b[ib])
        rel = relative_states(state.pos[[i, j]], state.psi[[i, j]], np.array([[1], [0]]))[:, 0]
        vals = []
        for u, w, r in ((i, j, rel[0]), (j, i, rel[1])):
            tab = tset.table(int(params.safety_airframe[u]), int(params.safety_airframe[w]))
            g = tab.victory.grid
            vals.append((float(interpolate(g, tab.victory.values, r[None], outside="clamp")[0]),
                         float(interpolate(g, tab.conflict, r[None], outside="clamp")[0])))  # fmt: skip
        print(f"  t {state.t:5.0f}  pair {i}, {j}  d {d.min():5.1f}  psi "
              f"{np.degrees(state.psi[i]):5.0f} {np.degrees(state.psi[j]):5.0f}  rel "
              f"({rel[0, 0]:.1f}, {rel[0, 1]:.1f}, {np.degrees(rel[0, 2]):.0f} deg)  V "
              f"{vals[0][0]:.1f} {vals[1][0]:.1f}  C {vals[0][1]:.1f} {vals[1][1]:.1f}  class "
              f"{state.safety[i]} {state.safety[j]}")  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="what", required=True)
    s = sub.add_parser("super")
    s.add_argument("--n", type=int, default=64, help="N, or the encounters of --family")
    s.add_argument("--family", choices=bl.FAMILIES, help="a generated family's packed world")
    s.add_argument("--max-neighbors", type=int, help="default: the benchmark's (N - 1)")
    s.add_argument("--threshold", type=float, default=10.0)
    s.add_argument("--pairs", type=int, default=2)
    lk = sub.add_parser("lock")
    lk.add_argument("--family", default="converging", choices=bl.FAMILIES)
    lk.add_argument("--speed-classes", type=float, default=0.1)
    lk.add_argument("--swarms", default="10,11")
    lk.add_argument("--bands", action="store_true", help="band tables for every class")
    for q in (s, lk):
        q.add_argument("--method", default="rules+hji/member", choices=list(bl.METHODS)[:2])
        q.add_argument("--safety-radius", type=float, default=10.0)
    args = p.parse_args()
    (trace_super if args.what == "super" else trace_lock)(args)


if __name__ == "__main__":
    main()
