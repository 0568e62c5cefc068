"""Simulation 1 of the seed (§5.1): swarm encounters under no, overall and member evasion.

Each built-in encounter (head-on, 90° and 135° crossings, a swarm against one non-cooperative
intruder) is flown with every swarm on the same mechanism. The comparison measures what the seed's
Figs 3–5 show, plus what a user needs to trust the numbers: separations, collisions, track cost,
turn rates and the time to re-form.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..scenario import Scenario, build, load_scenario, parse_scenario, schedule
from ..simulate import Run, simulate

__all__ = ["ENCOUNTERS", "MECHANISM_ORDER", "Encounter", "fly", "reform_time", "row", "run_all"]

ENCOUNTERS = ("head-on", "crossing", "crossing-135", "intruder")
MECHANISM_ORDER = ("none", "overall", "member")
#: a swarm has re-formed when its scale is back within this factor of its scale before the encounter
REFORM_FACTOR = 1.25


@dataclass(eq=False)
class Encounter:
    """One encounter flown under one mechanism."""

    name: str
    mechanism: str
    scenario: Scenario
    run: Run


def with_mechanism(sc: Scenario, mechanism: str) -> Scenario:
    """The scenario with every swarm on ``mechanism`` (re-validated)."""
    raw = sc.model_dump()
    for swarm in raw["swarms"]:
        swarm["mechanism"] = mechanism
    return parse_scenario(raw, sc.name)


def fly(name: str, mechanism: str, seed: int | None = None) -> Encounter:
    """Fly the built-in encounter ``name`` with every swarm on ``mechanism``."""
    overrides = {} if seed is None else {"simulation.seed": seed}
    sc = with_mechanism(load_scenario(name, overrides), mechanism)
    state, params = build(sc)
    return Encounter(name, mechanism, sc, simulate(state, params, *schedule(sc)))


def reform_time(run: Run, swarm: int) -> float:
    """Seconds from the end of the swarm's last evasion until its scale is back within
    ``REFORM_FACTOR`` of its scale when the evasion began; 0 if it never evaded, NaN if it never
    re-formed."""
    alert = run.alert[:, swarm]
    if not alert.any():
        return 0.0
    first = int(np.argmax(alert))
    last = len(alert) - 1 - int(np.argmax(alert[::-1]))
    target = REFORM_FACTOR * run.scale[first, swarm]
    after = np.flatnonzero(run.scale[last:, swarm] <= target)
    return float(run.t[last + after[0]] - run.t[last]) if after.size else math.nan


def row(e: Encounter) -> dict:
    """The comparison-table row of one encounter under one mechanism."""
    run, sc = e.run, e.scenario
    swarms = range(len(sc.swarms))  # intruders are groups too, but not swarms
    members = np.isin(run.swarm, list(swarms))
    expanded = run.expanded[:, list(swarms)].any(axis=1)
    within = run.min_within[:, list(swarms)].min(axis=1)
    dmin = min(s.distances.min_interval for s in sc.swarms)
    reform = [reform_time(run, s) for s in swarms]
    return {
        "encounter": e.name,
        "mechanism": e.mechanism,
        "min_sep_within_m": float(within.min()),
        "min_sep_within_normal_m": float(within[~expanded].min())
        if (~expanded).any()
        else math.nan,
        "min_interval_m": dmin,
        "min_sep_across_m": float(run.min_across.min()),
        "collision_pair_samples": int(run.collisions.sum()),
        "track_cost_rad_s": float(run.track_cost[members].mean()),
        "heading_change_rad": float(run.heading_change[members].mean()),
        "mean_turn_rate_rad_s": float(run.heading_change[members].mean() / run.duration),
        "peak_turn_rate_rad_s": float(run.peak_turn_rate[members].max()),
        "time_to_reform_s": float(max(reform)) if not any(map(math.isnan, reform)) else math.nan,
    }


def run_all(
    encounters: tuple[str, ...] = ENCOUNTERS,
    mechanisms: tuple[str, ...] = MECHANISM_ORDER,
    seed: int | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> list[Encounter]:
    """Fly every encounter under every mechanism; ``progress(done, total, label)`` after each."""
    out, total = [], len(encounters) * len(mechanisms)
    for name in encounters:
        for mech in mechanisms:
            out.append(fly(name, mech, seed))
            if progress is not None:
                progress(len(out), total, f"{name} / {mech}")
    return out
