"""Stranded members on the encounters of one draw whose destinations lie close together.

Issue 11, fifth session (docs/results.md, "Stranded members (fifth session)"). Draws ``n``
generated encounters of a family and keeps those whose swarms' destinations are closer than
``--gap`` m plus the two swarms' half-spreads (the encounters where swarms hold within detection
of each other, where the `turns` family's stranded members were), or the first ``--first``
encounters. It flies them in one world under the member mechanism (or ``--mechanism``), plus
every swarm alone for the undisturbed times, with the run as long as the whole draw's longest encounter (as
``swarmguard experiment encounters`` flies them). It prints collisions, routes within 1.5x,
stranded members (the experiment's own measure) and the late swarms. Not part of `make test`.

    python benchmarks/strand_subset.py --family turns --n 200 --seed 5 --gap 700

``--largest M`` keeps instead the encounters whose largest swarm has at least M members (the
`sizes` family's stranding, tenth session), ``--limit K`` the first K of those kept.

``--after S`` (with ``--own-end``) measures S seconds after each encounter's own end instead.

``--member-weights RULE=W,...`` flies every swarm with these member-mechanism weights (the rest
the defaults), e.g. ``cohesion=0.5,alliance=1`` (eighteenth session's study); ``--distances
NAME=M,...`` the same for the distances, e.g. ``expanded_interval=60`` (no opening).

``--own-end`` measures each encounter at its own end (as ``experiment encounters`` does since the
eighth session); ``--no-hold-case`` flies the member mechanism without its hold case (a holding
member opens the swarm as on its route, as before the ninth session), for the side-by-side in
docs/model.md, "At a hold, the member mechanism does not open the swarm":

    python benchmarks/strand_subset.py --family turns --n 1000 --seed 1 --safety filter --own-end
    python benchmarks/strand_subset.py --family turns --n 1000 --seed 1 --safety filter --own-end \
        --no-hold-case
"""

from __future__ import annotations

import argparse
import importlib
import time

import numpy as np

from swarmguard.encounters import generate
from swarmguard.experiments.encounters import COMPLETION_FACTOR, fly, pack, rows, stranded_against
from swarmguard.scenario.schema import DistancesConfig, MemberWeightsConfig


def _gap(e) -> float:
    """Smallest distance between two swarms' destinations less their half-spreads [m]."""
    ends = [np.asarray(s["waypoints"][-1][:2], float) for s in e.swarms]
    sp = [s["spread"] for s in e.swarms]
    pairs = [(a, b) for a in range(len(ends)) for b in range(a + 1, len(ends))]
    return min((np.linalg.norm(ends[a] - ends[b]) - (sp[a] + sp[b]) / 2 for a, b in pairs),
               default=np.inf)  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", default="turns")
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--gap", type=float, default=700.0)
    ap.add_argument("--first", type=int, default=0, help="the first N encounters instead")
    ap.add_argument(
        "--largest",
        type=int,
        default=0,
        help="instead of --gap: the encounters whose largest swarm has at least this many members",
    )
    ap.add_argument("--limit", type=int, default=0, help="at most this many of the kept (0: all)")
    ap.add_argument("--safety", default="off")
    ap.add_argument("--mechanism", default="member", choices=["member", "overall", "none"])
    ap.add_argument("--own-end", action="store_true", help="measure each encounter at its own end")
    ap.add_argument(
        "--no-hold-case",
        action="store_true",
        help="holding members open the swarm too (the mechanism before its hold case)",
    )
    ap.add_argument(
        "--after",
        type=float,
        default=0.0,
        help="with --own-end: measure this many seconds after each encounter's own end (the "
        "world flies that much longer), to see whether the members counted are still closing in",
    )
    ap.add_argument(
        "--member-weights",
        default="",
        metavar="RULE=W,...",
        help="set these member-mechanism weights on every swarm (e.g. cohesion=0.5,alliance=1)",
    )
    ap.add_argument(
        "--distances",
        default="",
        metavar="NAME=M,...",
        help="set these distances [m] on every swarm (e.g. expanded_interval=60)",
    )
    a = ap.parse_args()

    def pairs(option: str, text: str, names) -> dict[str, float]:
        out = {}
        for item in filter(None, (x.strip() for x in text.split(","))):
            name, _, value = item.partition("=")
            name = name.strip()
            if name not in names:
                ap.error(f"{option}: expected a name in {sorted(names)}, got {name!r}")
            try:
                out[name] = float(value)
            except ValueError:
                ap.error(f"{option}: expected NAME=number, got {item!r}")
        return out

    member_weights = pairs("--member-weights", a.member_weights, MemberWeightsConfig.model_fields)
    distances = pairs("--distances", a.distances, DistancesConfig.model_fields)
    if a.after < 0 or (a.after and not a.own_end):
        ap.error("--after: expected seconds >= 0, with --own-end")
    if a.no_hold_case:  # the step's decision without the held members (simulate imports decide)
        sim = importlib.import_module("swarmguard.simulate")
        decide = sim.decide
        sim.decide = lambda swarm, threats, params, held=None: decide(swarm, threats, params)
    units = generate(a.family, a.n, a.seed)
    for e in units:  # the scenario checks the values (ranges, order) when packed
        for sw in e.swarms:
            if member_weights:
                sw["weights_member"] = {**sw.get("weights_member", {}), **member_weights}
            if distances:
                sw["distances"] = {**sw.get("distances", {}), **distances}
    duration = max(e.duration for e in units) + a.after
    if a.first:
        keep = list(range(a.first))
    elif a.largest:
        keep = [i for i, e in enumerate(units) if max(s["count"] for s in e.swarms) >= a.largest]
    else:
        keep = [i for i, e in enumerate(units) if _gap(e) < a.gap]
    if a.limit:
        keep = keep[: a.limit]
    sub = [units[i] for i in keep]
    t0 = time.perf_counter()
    sc, groups, _ = pack(sub, "none", "off", alone=True, duration=duration)
    ends_alone = [e.duration + a.after for e in sub for _ in e.swarms] if a.own_end else None
    alone = fly(sc, groups, groups.size, ends=ends_alone)
    sc, groups, offsets = pack(sub, a.mechanism, a.safety, duration=duration)
    ends = [e.duration + a.after for e in sub] if a.own_end else None
    f = fly(sc, groups, len(sub), offsets, ends=ends)
    f.family, f.undisturbed_t = a.family, alone.done_t
    f.stranded = stranded_against(f, alone)
    f.stranded_arrival = stranded_against(f, alone, arrival=True)
    r = rows([f])[0]
    print(f"{len(sub)} encounters: collided {r['collided']}, min sep {r['min_sep_m']:.2f} m, "
          f"in time {r['completed_in_time']:.4f}, completed {r['completed']:.4f}, stranded "
          f"{r['stranded_members']} in {r['encounters_stranding']}, at arrival "
          f"{r['stranded_at_arrival']}, re-formed {r['reformed']:.3f} "
          f"[{time.perf_counter() - t0:.0f} s]")  # fmt: skip
    per = np.bincount(f.swarm_slot, f.stranded, len(sub))
    print("stranding (encounter, members):", [(keep[m], int(per[m])) for m in np.flatnonzero(per)])
    ratio = f.time_ratio()
    late = np.flatnonzero(ratio > COMPLETION_FACTOR)
    print("late (encounter, ratio):", [(keep[int(f.swarm_slot[s])], round(float(ratio[s]), 2))
                                       for s in late])  # fmt: skip


if __name__ == "__main__":
    main()
