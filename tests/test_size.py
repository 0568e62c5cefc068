"""Swarm size: one swarm flying alone (mechanism "none", no filter) keeps every pair apart at 50 and
100 members, in the plane and in 3-D. The 100-seed check is benchmarks/size_study.py (results.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmguard import build, simulate
from swarmguard.scenario import parse_scenario, schedule


def fly(n: int, seed: int, duration: float, **swarm):
    raw = {
        "name": f"alone-{n}",
        "simulation": {"duration": duration, "seed": seed, "planar": swarm.pop("planar", True)},
        "swarms": [{"count": n, "waypoints": [[3000.0, 0.0, 100.0]], **swarm}],
    }
    sc = parse_scenario(raw)
    state, params = build(sc)
    return sc, simulate(state, params, *schedule(sc))  # metrics sampled every step


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_dense_swarm_of_100_alone_never_collides(seed):
    # issue 11's start: a 40 m lattice (every member starts inside d_min of several mates)
    side = math.ceil(math.sqrt(100))
    sc, run = fly(100, seed, 60.0, spread=40.0 * side, heading_spread_deg=10.0, lookahead=400.0)
    rc = sc.swarms[0].distances.collision_radius
    assert run.collisions.sum() == 0
    assert run.min_within.min() > rc
    # and it is a flock, not a gas: it heads for its target and does not weave at the turn limit
    assert run.heading_change.mean() / run.final.t < 0.4  # rad/s (limit 0.667)
    centroid = run.frames_pos.mean(axis=1)
    assert centroid[-1, 0] - centroid[0, 0] > 0.8 * 20.0 * 60.0


def test_a_swarm_of_50_in_3d_never_collides_and_reaches_its_target():
    sc, run = fly(
        50, 4, 200.0, planar=False, spread=300.0 * (50 / 12) ** (1 / 3), heading_deg=90.0,
        heading_spread_deg=45.0, waypoints=[[3000.0, 0.0, 300.0]],
    )  # fmt: skip
    assert run.collisions.sum() == 0
    assert run.min_within.min() > sc.swarms[0].distances.collision_radius
    assert np.ptp(run.frames_pos[:, :, 2]) > 50.0  # really 3-D
    assert (run.final.waypoint > 0).all()  # the route (one waypoint) is complete
