"""How the default rule weights were chosen: collisions over many seeds, for variants of the defaults.

Runs each built-in scenario over seeds 1..S for the defaults and a few variants (the seed's
dispersion rule as it was before issue 11, the seed's likely weights, a distance-growing dispersion
weight, a stiffer heading gain) and prints, per variant, how many
runs had any pair inside the collision radius, the worst and median minimum separation, and the mean
turn rate. Not part of `make test`; takes a few minutes.

    .venv/bin/python benchmarks/defaults_study.py --seeds 12
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from size_study import seed_dispersion  # benchmarks/ is the script's folder
from swarmguard import build, load_scenario, simulate
from swarmguard.rules import RULES, Rule, RuleOutput
from swarmguard.scenario import parse_scenario, schedule

SEED_DISPERSION = Rule("dispersion", seed_dispersion, seed_dispersion, "seed eqs (20)-(23)")


def growing_dispersion(base: Rule) -> Rule:
    """Dispersion whose weight grows as the nearest member closes in (the form of seed eq. 32)."""

    def gain_of(s, active):
        rc = s.collision_radius
        span = s.min_interval - rc
        gap = np.maximum(s.mates.dist[:, 0] - rc, span / 1e6)
        return np.where(active, np.maximum(1.0, span / gap), 1.0)

    def fn(s, out=None):
        out = base.fn(s, out)
        gain = gain_of(s, out.active)
        if out.gain is None:
            return RuleOutput(out.psi, out.gamma, out.active, gain)
        out.gain[:] = gain
        return out

    return Rule("dispersion", fn, fn, "variant")


def with_dispersion(rule: Rule) -> tuple[Rule, ...]:
    return tuple(rule if r.name == "dispersion" else r for r in RULES)


VARIANTS = {
    "defaults": ({}, RULES),
    "seed's dispersion (centroid, constant weight; before issue 11)": (
        {},
        with_dispersion(SEED_DISPERSION),
    ),
    "seed-like weights (dispersion 3, d_min 30 m) on the seed's dispersion": (
        {"weights": {"dispersion": 3.0}, "distances": {"min_interval": 30.0}},
        with_dispersion(SEED_DISPERSION),
    ),
    "growing dispersion weight on the seed's dispersion": (
        {},
        with_dispersion(growing_dispersion(SEED_DISPERSION)),
    ),
    "k_psi = 2": ({"uav": {"k_psi": 2.0}}, RULES),
}


def one(name: str, seed: int, changes: dict, rules) -> tuple[float, bool, float]:
    raw = load_scenario(name, {"simulation.seed": seed}).model_dump()
    for swarm in raw["swarms"]:
        for table, values in changes.items():
            swarm[table].update(values)
    sc = parse_scenario(raw)
    state, params = build(sc)
    n, rec, met = schedule(sc)
    run = simulate(state, params, n, rec, met, rules=rules)
    return (
        float(run.min_within.min()),
        bool(run.collisions.any()),
        float(run.heading_change.mean() / run.final.t),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--scenarios", default="single-swarm,two-swarms")
    args = ap.parse_args()
    seeds = range(1, args.seeds + 1)
    print(f"seeds 1..{args.seeds}; {time.strftime('%Y-%m-%d')}\n")
    print("| variant | scenario | runs with a collision | worst min sep [m] | median min sep [m] "
          "| mean turn rate [rad/s] |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for label, (changes, rules) in VARIANTS.items():
        for name in args.scenarios.split(","):
            r = np.array([one(name, s, changes, rules) for s in seeds])
            print(
                f"| {label} | {name} | {int(r[:, 1].sum())} / {len(r)} | {r[:, 0].min():.1f} "
                f"| {np.median(r[:, 0]):.1f} | {r[:, 2].mean():.3f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
