"""End to end: a scattered swarm forms up, homes on its target, and never collides."""

from __future__ import annotations

import numpy as np
import pytest

from swarmguard import build, load_scenario, simulate
from swarmguard.scenario import schedule


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_single_swarm_forms_up_reaches_target_without_collision(seed):
    sc = load_scenario("single-swarm", {"simulation.seed": seed})
    state, params = build(sc)
    n_steps, record_every, metrics_every = schedule(sc)
    run = simulate(state, params, n_steps, record_every, metrics_every)
    swarm = sc.swarms[0]
    rc = swarm.distances.collision_radius

    # safety: sampled every step, no pair ever inside the collision radius
    assert run.collisions.sum() == 0
    assert run.min_within.min() > rc

    # forms up: after the first minute the swarm is tighter than its scattered start
    start_scale = run.scale[0, 0]
    later = run.scale[run.t > 60.0, 0]
    assert np.median(later) < start_scale

    # reaches its target: the centroid passes within the capture radius of the waypoint
    target = np.asarray(swarm.waypoints[-1])
    centroid = run.frames_pos.mean(axis=1)
    assert np.linalg.norm(centroid - target, axis=1).min() < swarm.capture_radius
    # and every member's route is complete by the end
    assert (run.final.waypoint > params.waypoint_last).all()


def test_three_d_swarm_climbs_to_its_target_without_collision():
    sc = load_scenario("single-swarm-3d")
    state, params = build(sc)
    run = simulate(state, params, *schedule(sc))
    assert run.collisions.sum() == 0
    assert (run.final.waypoint > params.waypoint_last).all()
    # the path-angle bound holds and the swarm really used the vertical
    gmax = np.radians(sc.swarms[0].uav.max_path_angle_deg)
    assert np.abs(run.frames_gamma).max() <= gmax + 1e-12
    assert run.frames_pos[:, :, 2].max() > 250.0
