"""Safety and liveness of the decision layer on randomised encounter geometries (issue 11, item 3).

Run by hand (not in the suite)::

    .venv/bin/python benchmarks/filter_study.py --n 6 --size 20 --families crossing,head-on
    .venv/bin/python benchmarks/filter_study.py --n 4 --safety filter,off --mechanism member,none

Families, each drawn at random from ``--seed``: ``crossing`` (two swarms, angle uniform in
30–150°), ``head-on`` (lateral offset uniform in ±60 m), ``overtaking`` (same track, the rear swarm
1.3–1.9× faster), ``converging`` (3–4 swarms on bearings spread round the circle), ``intruder``
(a swarm and a faster intruder from any bearing). Every swarm's route passes the common meeting
point. A run lasts 1.5× the slowest swarm's undisturbed route time, so "complete" means
"complete within 1.5× undisturbed time". Printed per family and setting: encounters with a
collision, the closest pair, the share of swarms that completed their route, and the members
stranded (more than 500 m from their swarm's median position at the end).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from swarmguard.scenario.load import parse_scenario
from swarmguard.scenario.world import build, schedule
from swarmguard.simulate import simulate

FAMILIES = ("crossing", "head-on", "overtaking", "converging", "intruder")
STRANDED = 500.0


def _swarm(
    name, bearing_deg, dist, size, speed=20.0, lateral=0.0, mechanism="member", safety="filter"
):
    """A swarm starting ``dist`` from the origin on ``bearing_deg`` and flying through it."""
    b = math.radians(bearing_deg)
    ux, uy = math.cos(b), math.sin(b)
    nx, ny = -uy, ux
    start = [-ux * dist + nx * lateral, -uy * dist + ny * lateral, 100.0]
    end = [ux * 2500.0 + nx * lateral, uy * 2500.0 + ny * lateral, 100.0]
    return {
        "name": name, "count": size, "center": start, "spread": 25.0 * math.sqrt(size) * 2.2,
        "heading_deg": bearing_deg, "heading_spread_deg": 5.0, "waypoints": [end],
        "capture_radius": 150.0, "lookahead": 400.0, "mechanism": mechanism, "safety": safety,
        "uav": {"speed": speed},
    }  # fmt: skip


def geometry(family: str, rng: np.random.Generator, size: int, mechanism: str, safety: str):
    kw = {"mechanism": mechanism, "safety": safety}
    intruders = []
    if family == "crossing":
        a = rng.uniform(30, 150) * rng.choice([-1, 1])
        h = rng.uniform(0, 360)
        sw = [_swarm("a", h, 2000, size, **kw), _swarm("b", h + a, 2000, size, **kw)]
    elif family == "head-on":
        h = rng.uniform(0, 360)
        sw = [_swarm("a", h, 2000, size, **kw),
              _swarm("b", h + 180, 2000, size, lateral=rng.uniform(-60, 60), **kw)]  # fmt: skip
    elif family == "overtaking":
        h, k = rng.uniform(0, 360), rng.uniform(1.3, 1.9)
        sw = [_swarm("slow", h, 600, size, speed=15.0, **kw),
              _swarm("fast", h, 600 + 600 * k, size, speed=15.0 * k,
                     lateral=rng.uniform(-30, 30), **kw)]  # fmt: skip
    elif family == "converging":
        m = int(rng.integers(3, 5))
        h0 = rng.uniform(0, 360)
        sw = [_swarm(f"s{q}", h0 + 360 * q / m + rng.uniform(-15, 15), 2000 + rng.uniform(-150, 150),
                     size, **kw) for q in range(m)]  # fmt: skip
    elif family == "intruder":
        h, b = rng.uniform(0, 360), rng.uniform(0, 360)
        sw = [_swarm("a", h, 2000, size, **kw)]
        v = rng.uniform(20, 40)
        t_meet = 2000 / 20.0
        br = math.radians(b)
        intruders = [{"name": "x", "heading_deg": b, "speed": v,
                      "start": [-math.cos(br) * v * t_meet, -math.sin(br) * v * t_meet, 100.0]}]  # fmt: skip
    else:
        raise ValueError(family)
    slowest = max(
        math.dist(s["center"][:2], s["waypoints"][-1][:2]) / s["uav"]["speed"] for s in sw
    )
    raw = {"name": family, "swarms": sw, "intruders": intruders,
           "simulation": {"duration": 1.5 * slowest, "dt": 0.05, "seed": int(rng.integers(1 << 30)),
                          "planar": True, "record_interval": 10.0, "metrics_interval": 0.25}}  # fmt: skip
    return parse_scenario(raw, family)


def fly(sc):
    state, params = build(sc)
    n_steps, rec, met = schedule(sc)
    run = simulate(state, params, n_steps, rec, met)
    f = run.final
    members = ~params.scripted
    done, stranded = [], 0
    for k in range(len(sc.swarms)):
        m = f.swarm == k
        done.append(bool((f.waypoint[m] > params.waypoint_last[m]).all()))
        c = np.median(f.pos[m], axis=0)
        stranded += int((np.linalg.norm(f.pos[m] - c, axis=1) > STRANDED).sum())
    s = run.summary()
    closest = min(
        [v for v in (s.get("min_separation_within_m") or []) if v is not None]
        + [s.get("min_separation_across_m") or math.inf]
    )
    counts = np.array(run.safety_counts).sum(0) if len(run.safety_counts) else np.zeros(3)
    return {
        "collided": s["collision_pair_samples"] > 0, "closest": closest, "done": done,
        "stranded": stranded, "emergency": int(counts[2]) if counts.size > 2 else 0,
        "members": int(members.sum()),
    }  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4, help="encounters per family")
    ap.add_argument("--size", type=int, default=20, help="members per swarm")
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--safety", default="filter")
    ap.add_argument("--mechanism", default="member")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    print("| family | mechanism | safety | collided | closest [m] | swarms complete | stranded | "
          "emergency samples | wall [s] |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for fam in a.families.split(","):
        for mech in a.mechanism.split(","):
            for saf in a.safety.split(","):
                rng = np.random.default_rng([a.seed, FAMILIES.index(fam)])
                t0, res = time.time(), []
                for _ in range(a.n):
                    res.append(fly(geometry(fam, rng, a.size, mech, saf)))
                done = [d for r in res for d in r["done"]]
                print(
                    f"| {fam} | {mech} | {saf} | {sum(r['collided'] for r in res)} / {a.n} | "
                    f"{min(r['closest'] for r in res):.1f} | {sum(done)} / {len(done)} | "
                    f"{sum(r['stranded'] for r in res)} | {sum(r['emergency'] for r in res)} | "
                    f"{time.time() - t0:.0f} |",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
