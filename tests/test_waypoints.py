"""Routes: current targets and swarm-level capture, compiled against the NumPy oracle."""

from __future__ import annotations

import numpy as np
import pytest

from swarmguard.kinematics import unit_velocity
from swarmguard.state import velocity
from swarmguard.waypoints import capture, capture_reference, targets, targets_reference

WAYPOINTS = np.array([[100.0, 0.0, 0.0], [200.0, 0.0, 0.0], [0.0, 500.0, 50.0]])


@pytest.mark.parametrize("impl", [targets, targets_reference])
def test_targets(impl):
    # swarm A's route is waypoints 0-1, swarm B's is 2, a third UAV has no route, one is past its end
    waypoint = np.array([0, 1, 2, -1, 2])
    last = np.array([1, 1, 2, -1, 1])
    t = impl(waypoint, WAYPOINTS, last)
    np.testing.assert_array_equal(t[:3], WAYPOINTS[[0, 1, 2]])
    assert np.isnan(t[3]).all() and np.isnan(t[4]).all()


def test_targets_without_any_route():
    for impl in (targets, targets_reference):
        t = impl(np.array([-1, -1]), np.empty((0, 3)), np.array([-1, -1]))
        assert t.shape == (2, 3) and np.isnan(t).all()


@pytest.mark.parametrize("impl", [capture, capture_reference])
def test_capture_is_by_swarm_centroid(impl):
    # swarm 0: two members straddle waypoint 0 at (100, 0, 0); each is 60 m from it, the centroid 0 m
    # swarm 1: its centroid is 200 m from waypoint 2, so it keeps its waypoint
    pos = np.array(
        [[100.0, 60.0, 0.0], [100.0, -60.0, 0.0], [0.0, 300.0, 50.0], [0.0, 300.0, 50.0]]
    )
    swarm = np.array([0, 0, 1, 1])
    waypoint = np.array([0, 0, 2, 2])
    last = np.array([1, 1, 2, 2])
    target = targets(waypoint, WAYPOINTS, last)
    radius = np.full(4, 50.0)  # smaller than any member's own distance to its waypoint
    out = impl(pos, swarm, waypoint, target, radius, last, 2)
    np.testing.assert_array_equal(out, [1, 1, 2, 2])


@pytest.mark.parametrize("impl", [capture, capture_reference])
def test_capture_past_last_waypoint_ends_the_route(impl):
    pos = np.array([[0.0, 500.0, 50.0]])
    waypoint, last = np.array([2]), np.array([2])
    target = targets(waypoint, WAYPOINTS, last)
    once = impl(pos, np.array([0]), waypoint, target, np.array([10.0]), last, 1)
    assert once[0] == 3
    # a finished route stays finished
    t2 = targets(once, WAYPOINTS, last)
    assert np.isnan(t2).all()
    assert impl(pos, np.array([0]), once, t2, np.array([10.0]), last, 1)[0] == 3


def test_capture_matches_reference_on_random_routes():
    rng = np.random.default_rng(5)
    n, n_swarms = 400, 7
    wps = rng.uniform(-1000, 1000, (3 * n_swarms, 3))
    swarm = rng.integers(0, n_swarms, n)
    first = 3 * swarm
    last = first + 2
    waypoint = first + rng.integers(-1, 4, n)  # some before, inside and past their route
    waypoint = np.where(waypoint < first, -1, waypoint)
    pos = rng.uniform(-1000, 1000, (n, 3))
    target = targets(waypoint, wps, last)
    np.testing.assert_array_equal(target, targets_reference(waypoint, wps, last))
    radius = rng.uniform(100, 1500, n)
    a = capture(pos, swarm, waypoint, target, radius, last, n_swarms)
    b = capture_reference(pos, swarm, waypoint, target, radius, last, n_swarms)
    np.testing.assert_array_equal(a, b)
    assert (a != waypoint).any() and (a == waypoint).any()


def test_unit_velocity_matches_state_velocity():
    rng = np.random.default_rng(2)
    psi, gamma = rng.uniform(-np.pi, np.pi, 50), rng.uniform(-1.2, 1.2, 50)
    v = unit_velocity(psi, gamma)
    np.testing.assert_allclose(v, velocity(psi, gamma), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, rtol=1e-14)
