"""Simulation 1 of the seed (§5.1): swarm encounters under no, overall and member evasion.

Each built-in encounter (head-on, 90° and 135° crossings, a swarm against one non-cooperative
intruder) is flown with every swarm on the same mechanism. The comparison measures what the seed's
Figs 3–5 show, plus what a user needs to trust the numbers: separations, collisions, track cost,
turn rates, how far each swarm opened and the time to re-form.

Scale ratio: a swarm's scale (largest member-to-centroid distance) divided by its scale at the
sample its evasion began (the first sample any member flew an evasion mode). The table gives its
peak during the evasion (first to last evading sample), per swarm, and the time to re-form against
``REFORM_FACTOR`` (see :func:`reform_time`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..scenario import Scenario, build, load_scenario, parse_scenario, schedule
from ..simulate import Run, simulate

__all__ = [
    "ENCOUNTERS",
    "MECHANISM_ORDER",
    "REFORM_FACTOR",
    "Encounter",
    "fly",
    "peak_scale_ratio",
    "reform_time",
    "row",
    "run_all",
    "scale_ratio",
]

ENCOUNTERS = ("head-on", "crossing", "crossing-135", "intruder")
MECHANISM_ORDER = ("none", "overall", "member")
#: a swarm has re-formed when its scale ratio (scale / scale when its evasion began) is back
#: within this factor, for the rest of the run
REFORM_FACTOR = 1.25
#: the table has a peak-ratio column for at least this many swarms (NaN where there are fewer)
TABLE_SWARMS = 2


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


def _evasion(run: Run, swarm: int) -> tuple[int, int] | None:
    """Metric-sample indices of the first and last sample the swarm evaded (None: never)."""
    alert = run.alert[:, swarm]
    if not alert.any():
        return None
    return int(np.argmax(alert)), len(alert) - 1 - int(np.argmax(alert[::-1]))


def scale_ratio(run: Run, swarm: int) -> np.ndarray:
    """``[T]`` the swarm's scale divided by its scale when its evasion began (NaN: never
    evaded)."""
    span = _evasion(run, swarm)
    if span is None:
        return np.full(run.t.size, math.nan)
    return run.scale[:, swarm] / run.scale[span[0], swarm]


def peak_scale_ratio(run: Run, swarm: int) -> float:
    """Peak of :func:`scale_ratio` during the evasion (first to last evading sample); NaN if the
    swarm never evaded."""
    span = _evasion(run, swarm)
    if span is None:
        return math.nan
    return float(scale_ratio(run, swarm)[span[0] : span[1] + 1].max())


def reform_time(run: Run, swarm: int) -> float:
    """Seconds from the end of the swarm's last evasion (its last evading sample) until its scale
    ratio is first back within ``REFORM_FACTOR``.

    0 means the ratio was already within the factor when the evasion ended; it does *not* mean
    the swarm never grew beyond it during the evasion (that is :func:`peak_scale_ratio`). 0 also
    if the swarm never evaded; NaN if the ratio never came back within the factor. Later growth
    is not counted: at the end of its route a swarm's homing goes quiet and its scale drifts, which
    has nothing to do with the encounter.
    """
    span = _evasion(run, swarm)
    if span is None:
        return 0.0
    last = span[1]
    back = np.flatnonzero(scale_ratio(run, swarm)[last:] <= REFORM_FACTOR)
    return float(run.t[last + back[0]] - run.t[last]) if back.size else math.nan


def row(e: Encounter) -> dict:
    """The comparison-table row of one encounter under one mechanism."""
    run, sc = e.run, e.scenario
    swarms = range(len(sc.swarms))  # intruders are groups too, but not swarms
    members = np.isin(run.swarm, list(swarms))
    expanded = run.expanded[:, list(swarms)].any(axis=1)
    within = run.min_within[:, list(swarms)].min(axis=1)
    dmin = min(s.distances.min_interval for s in sc.swarms)
    reform = [reform_time(run, s) for s in swarms]
    peaks = [peak_scale_ratio(run, s) for s in swarms]
    peaks += [math.nan] * (TABLE_SWARMS - len(peaks))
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
        **{f"peak_scale_ratio_{k + 1}": v for k, v in enumerate(peaks)},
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
