"""Trace one generated encounter inside its packed world: each swarm's centroid, waypoint, spread,
mechanism modes, the members farther than ``--far`` from the centroid and (with the filter) the
decision layer's classes every few seconds. A far member's offset is given as (along, across)
the swarm's mean heading [m]: (-600,+20) is 600 m behind.

Issue 11 (docs/results.md, "Late swarms in `turns`"). The encounter is flown inside the packed world
of the draw's first ``idx + 1`` encounters, so its swarms keep the ids, and therefore the follow
partners, they have in ``swarmguard experiment encounters`` (flown alone in a world of its own, an
encounter draws other partners and can fly differently). Not part of `make test`; always exits 0.

    python benchmarks/encounter_trace.py --family turns --n 200 --seed 9 --encounter 160
"""

from __future__ import annotations

import argparse

import numpy as np

from swarmguard.encounters import generate
from swarmguard.experiments.encounters import pack
from swarmguard.mechanisms import MODES
from swarmguard.scenario import build
from swarmguard.simulate import step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", default="turns")
    ap.add_argument("--n", type=int, default=200, help="encounters in the draw")
    ap.add_argument("--seed", type=int, default=9)
    ap.add_argument("--encounter", type=int, required=True, help="index in the draw")
    ap.add_argument("--mechanism", default="member")
    ap.add_argument("--safety", default="off")
    ap.add_argument("--every", type=float, default=5.0, help="seconds between lines")
    ap.add_argument(
        "--far", type=float, default=500.0, help="members farther than this from the centroid [m]"
    )
    a = ap.parse_args()
    units = generate(a.family, a.n, a.seed)
    if not 0 <= a.encounter < len(units):
        ap.error(f"--encounter: expected 0 ... {len(units) - 1}, got {a.encounter}")
    duration = max(e.duration for e in units)
    sc, groups, offsets = pack(units[: a.encounter + 1], a.mechanism, a.safety, duration=duration)
    state, params = build(sc)
    mine = [int(g) for g in np.flatnonzero(groups == a.encounter)]
    swarms = [g for g in mine if not params.scripted[state.swarm == g].any()]
    origin = np.r_[offsets[a.encounter], 0.0]
    steps = round(sc.simulation.duration / sc.simulation.dt)
    every = max(1, round(a.every / sc.simulation.dt))
    print(
        f"encounter {a.encounter}: swarms {swarms} (centroids relative to the encounter's origin)"
    )
    for k in range(steps + 1):
        if k % every == 0:
            parts = [f"t={state.t:6.1f}"]
            for g in swarms:
                m = state.swarm == g
                c = state.pos[m].mean(axis=0)
                dist = np.linalg.norm(state.pos[m] - c, axis=1)
                spread = float(dist.max())
                far = int((dist > a.far).sum())
                modes = ""
                if state.mode is not None:
                    count = np.bincount(state.mode[m], minlength=len(MODES))
                    modes = ",".join(f"{MODES[i]}:{int(count[i])}" for i in np.flatnonzero(count))
                if state.safety is not None:
                    cls = np.bincount(state.safety[m], minlength=3)
                    modes += f" free/conflict/emergency {cls[0]}/{cls[1]}/{cls[2]}"
                where = ""
                if far:  # each far member's offset along and across the swarm's mean heading
                    v = np.array([np.cos(state.psi[m]).mean(), np.sin(state.psi[m]).mean()])
                    u = v / max(float(np.linalg.norm(v)), 1e-9)
                    off = state.pos[m][dist > a.far] - c
                    where = " at " + " ".join(
                        f"({o[0] * u[0] + o[1] * u[1]:+.0f},{-o[0] * u[1] + o[1] * u[0]:+.0f})"
                        for o in off
                    )
                c = c - origin
                parts.append(f"s{g} n={int(m.sum())} wp={int(state.waypoint[m][0])} "
                             f"c=({c[0]:.0f},{c[1]:.0f}) spread={spread:.0f} far={far}{where} "
                             f"{modes}")  # fmt: skip
            print(" | ".join(parts), flush=True)
        if k < steps:
            state = step(state, params)


if __name__ == "__main__":
    main()
