"""Swarm size: does one swarm flying alone (mechanism "none", no filter) keep every pair apart?

Flies swarms of 8 to 200 UAVs alone over many seeds from several kinds of start and prints, per size
and start, the runs with any pair inside the collision radius, the collision pair-samples, the worst
and median minimum separation, route completion and its time against the undisturbed time, the
formed scale and the heading weave. Metrics are sampled every step. Not part of `make test`.
Target: no run collides; the script exits 1 with a TARGET FAILED line per failing row otherwise.

Start kinds (target 3 km east of the start; N members, lattice side L = ceil(sqrt N)):

- dense: jittered lattice of spacing 40 m (side 40 L), heading east +-10 deg, lookahead 400 m
  (the start of issue 11's reproduction script);
- sparse: the same at spacing 100 m;
- scattered: the built-in single-swarm start scaled to N (side 400 sqrt(N / 12) m), heading north,
  +-45 deg, no lookahead;
- wide: lattice of spacing 60 m (d_min), headings anywhere (+-180 deg), lookahead 400 m;
- 3d: the built-in single-swarm-3d start scaled to N (cube 300 (N / 12)^(1/3) m, planar = false),
  target 3 km east and 200 m up.

`--rules seed` flies the seed's dispersion (away from the centroid of the members closer than
d_min, constant weight; the rule before issue 11), for the before/after comparison.

    .venv/bin/python benchmarks/size_study.py --seeds 20
    .venv/bin/python benchmarks/size_study.py --sizes 100 --kinds dense,scattered --seeds 100
    .venv/bin/python benchmarks/size_study.py --rules seed --seeds 10
"""

from __future__ import annotations

import argparse
import math
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from swarmguard import build, simulate
from swarmguard.kinematics import wrap_angle
from swarmguard.rules import RULES, Rule, RuleOutput
from swarmguard.scenario import parse_scenario, schedule
from targets import check_line, exit_status  # benchmarks/ is the script's folder

KINDS = ("dense", "sparse", "scattered", "wide", "3d")
SIZES = (8, 12, 20, 50, 100, 200)
ROUTE = 3000.0  # m
SPEED = 20.0  # m/s, the default airframe


def seed_dispersion(s, out=None):
    """The seed's dispersion (the rule before issue 11): away from the centroid of the members
    closer than d_min, constant weight (NumPy; fills ``out`` in place)."""
    close = (s.mates.idx >= 0) & (s.mates.dist < s.min_interval[:, None])
    m = close.sum(axis=1)
    pts = np.where(close[..., None], s.pos[np.maximum(s.mates.idx, 0)], 0.0)
    d = s.pos - pts.sum(axis=1) / np.maximum(m, 1)[:, None]
    active = (m > 0) & (np.linalg.norm(d, axis=1) > 1e-9)
    psi = np.where(active, np.arctan2(d[:, 1], d[:, 0]), s.psi)
    gamma = np.where(active, np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])), s.gamma)
    if out is None:
        return RuleOutput(psi, gamma, active)
    out.psi[:], out.gamma[:], out.active[:] = psi, gamma, active
    if out.gain is not None:
        out.gain[:] = 1.0
    return out


RULE_SETS = {
    "current": RULES,
    "seed": tuple(
        Rule("dispersion", seed_dispersion, seed_dispersion, "seed")
        if r.name == "dispersion"
        else r
        for r in RULES
    ),
}


def scenario(n: int, kind: str, seed: int, duration: float) -> dict:
    side = math.ceil(math.sqrt(n))
    swarm = {"count": n, "waypoints": [[ROUTE, 0.0, 100.0]], "capture_radius": 150.0}
    planar = True
    if kind == "dense":
        swarm |= {"spread": 40.0 * side, "heading_spread_deg": 10.0, "lookahead": 400.0}
    elif kind == "sparse":
        swarm |= {"spread": 100.0 * side, "heading_spread_deg": 10.0, "lookahead": 400.0}
    elif kind == "scattered":
        swarm |= {"spread": 400.0 * math.sqrt(n / 12), "heading_deg": 90.0,
                  "heading_spread_deg": 45.0}  # fmt: skip
    elif kind == "wide":
        swarm |= {"spread": 60.0 * side, "heading_spread_deg": 180.0, "lookahead": 400.0}
    elif kind == "3d":
        swarm |= {"spread": 300.0 * (n / 12) ** (1 / 3), "heading_deg": 90.0,
                  "heading_spread_deg": 45.0, "waypoints": [[ROUTE, 0.0, 300.0]]}  # fmt: skip
        planar = False
    else:
        raise ValueError(f"unknown start kind {kind!r}; expected one of {', '.join(KINDS)}")
    return {
        "name": f"size-{kind}-{n}",
        "simulation": {"duration": duration, "seed": seed, "planar": planar},
        "swarms": [swarm],
    }


def one(args) -> dict:
    n, kind, seed, duration, rules = args
    sc = parse_scenario(scenario(n, kind, seed, duration))
    state, params = build(sc)
    n_steps, rec, met = schedule(sc)
    run = simulate(state, params, n_steps, rec, met, rules=RULE_SETS[rules])
    target = np.asarray(sc.swarms[0].waypoints[-1])
    centroid = run.frames_pos.mean(axis=1)
    inside = np.linalg.norm(centroid - target, axis=1) < sc.swarms[0].capture_radius
    t_done = float(run.frames_t[np.argmax(inside)]) if inside.any() else math.inf
    start = np.asarray(run.frames_pos[0].mean(axis=0))
    undisturbed = (np.linalg.norm(target - start) - sc.swarms[0].capture_radius) / SPEED
    formed = run.frames_t > 60.0
    psi = run.frames_psi[formed]
    mean_psi = np.angle(np.exp(1j * psi).mean(axis=1))
    spread = np.degrees(np.abs(wrap_angle(psi - mean_psi[:, None])).mean())
    return {
        "collided": bool(run.collisions.any()),
        "samples": int(run.collisions.sum()),
        "min_sep": float(run.min_within.min()),
        "done": bool((run.final.waypoint > params.waypoint_last).all()),
        "t_ratio": t_done / undisturbed,
        "scale": float(np.median(run.scale[run.t > 60.0, 0])),
        "turn_rate": float(run.heading_change.mean() / run.final.t),
        "heading_spread": float(spread),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds 0..S-1 per size and start")
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--duration", type=float, default=300.0, help="simulated seconds per run")
    ap.add_argument("--rules", choices=sorted(RULE_SETS), default="current")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    print(f"rules {args.rules}; seeds 0..{args.seeds - 1}; {args.duration:g} s; "
          f"{time.strftime('%Y-%m-%d')}\n")  # fmt: skip
    print("| N | start | runs with a collision | collision samples | worst min sep [m] "
          "| median min sep [m] | route done | median time / undisturbed | formed scale [m] "
          "| mean turn rate [rad/s] | heading spread [deg] |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    # the target: a swarm flying alone never collides, at any size and start
    check_lines = []
    with ProcessPoolExecutor(args.jobs) as pool:
        for n in map(int, args.sizes.split(",")):
            for kind in args.kinds.split(","):
                jobs = [(n, kind, s, args.duration, args.rules) for s in range(args.seeds)]
                r = list(pool.map(one, jobs))
                col = [x["collided"] for x in r]
                check_lines.append(
                    check_line(f"N = {n} {kind}: {sum(col)} / {len(r)} runs collide", not any(col))
                )
                sep = np.array([x["min_sep"] for x in r])
                print(
                    f"| {n} | {kind} | {sum(col)} / {len(r)} | {sum(x['samples'] for x in r)} "
                    f"| {sep.min():.1f} | {np.median(sep):.1f} | {sum(x['done'] for x in r)} / "
                    f"{len(r)} | {np.median([x['t_ratio'] for x in r]):.2f} "
                    f"| {np.median([x['scale'] for x in r]):.0f} "
                    f"| {np.mean([x['turn_rate'] for x in r]):.3f} "
                    f"| {np.mean([x['heading_spread'] for x in r]):.1f} |",
                    flush=True,
                )
    print("\n## Checks\n")
    print("\n".join(check_lines))
    raise SystemExit(exit_status(check_lines))


if __name__ == "__main__":
    main()
