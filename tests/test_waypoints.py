"""Routes: homing targets (direct and track-following) and swarm-level capture, against the oracle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarmguard.kinematics import unit_velocity
from swarmguard.state import velocity
from swarmguard.waypoints import (
    capture,
    capture_reference,
    route,
    route_reference,
    targets,
    targets_reference,
)

WAYPOINTS = np.array([[100.0, 0.0, 0.0], [200.0, 0.0, 0.0], [0.0, 500.0, 50.0]])


def _targets(impl, pos, swarm, waypoint, first, last, origin=None, lookahead=0.0, n_swarms=None):
    n = pos.shape[0]
    origin = np.zeros((n, 3)) if origin is None else origin
    n_swarms = int(swarm.max()) + 1 if n_swarms is None else n_swarms
    return impl(
        pos, swarm, waypoint, WAYPOINTS, first, last, origin, np.full(n, lookahead), n_swarms
    )


@pytest.mark.parametrize("impl", [targets, targets_reference])
def test_direct_targets(impl):
    # swarm 0's route is waypoints 0-1, swarm 1's is 2; a UAV with no route; one past its end
    pos = np.zeros((5, 3))
    swarm = np.array([0, 0, 1, 2, 0])
    waypoint = np.array([0, 1, 2, -1, 2])
    first = np.array([0, 0, 2, -1, 0])
    last = np.array([1, 1, 2, -1, 1])
    t = _targets(impl, pos, swarm, waypoint, first, last)
    np.testing.assert_array_equal(t[:3], WAYPOINTS[[0, 1, 2]])
    assert np.isnan(t[3]).all() and np.isnan(t[4]).all()


@pytest.mark.parametrize("impl", [targets, targets_reference])
def test_track_following_targets(impl):
    # one swarm of two on the leg origin (0,0,0) -> waypoint 0 (100,0,0), centroid 40 m off the track
    pos = np.array([[20.0, 30.0, 0.0], [20.0, 50.0, 0.0]])
    swarm = np.zeros(2, dtype=np.int64)
    waypoint, first, last = np.zeros(2, np.int64), np.zeros(2, np.int64), np.ones(2, np.int64)
    t = _targets(impl, pos, swarm, waypoint, first, last, lookahead=30.0)
    # centroid (20, 40) projects to (20, 0); 30 m ahead is (50, 0): every member steers along (30, -40)
    np.testing.assert_allclose(t - pos, [[30.0, -40.0, 0.0], [30.0, -40.0, 0.0]], atol=1e-12)
    # the lookahead point never passes the waypoint
    t = _targets(impl, pos, swarm, waypoint, first, last, lookahead=500.0)
    np.testing.assert_allclose(t - pos, [[80.0, -40.0, 0.0], [80.0, -40.0, 0.0]], atol=1e-12)


@pytest.mark.parametrize("impl", [targets, targets_reference])
def test_a_member_beyond_the_rejoin_radius_steers_back_toward_its_swarm(impl):
    # three members on the leg (0,0,0) -> (1000,0,0), centroid (0, 0): one 100 m and one 900 m
    # to the left, one 1,000 m to the right; rejoin radius 300 m, lookahead 400 m (P = (400, 0))
    pos = np.array([[0.0, 100.0, 0.0], [0.0, 900.0, 0.0], [0.0, -1000.0, 0.0]])
    swarm = np.zeros(3, dtype=np.int64)
    waypoint, first, last = np.zeros(3, np.int64), np.zeros(3, np.int64), np.zeros(3, np.int64)
    wps = np.array([[1000.0, 0.0, 0.0]])
    args = (pos, swarm, waypoint, wps, first, last, np.zeros((3, 3)), np.full(3, 400.0), 1)
    t = impl(*args, rejoin=np.full(3, 300.0))
    # within the radius: parallel to P - centroid, as without one
    np.testing.assert_allclose(t[0], pos[0] + [400.0, 0.0, 0.0], atol=1e-12)
    # beyond it: aimed at P + 300 m of its offset, so the farther out, the steeper the way back
    np.testing.assert_allclose(t[1], [400.0, 300.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(t[2], [400.0, -300.0, 0.0], atol=1e-9)
    back = [np.degrees(np.arctan2(abs((t - pos)[i, 1]), (t - pos)[i, 0])) for i in (1, 2)]
    assert 0 < back[0] < back[1] < 90
    # without one (None or inf), every member keeps its offset
    for rejoin in (None, np.full(3, np.inf)):
        np.testing.assert_array_equal(
            impl(*args, rejoin=rejoin) - pos, np.tile([400.0, 0, 0], (3, 1))
        )


def test_targets_without_any_route():
    for impl in (targets, targets_reference):
        t = impl(
            np.zeros((2, 3)), np.zeros(2, np.int64), np.array([-1, -1]), np.empty((0, 3)),
            np.array([-1, -1]), np.array([-1, -1]), np.zeros((2, 3)), np.zeros(2), 1,
        )  # fmt: skip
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
    radius = np.full(4, 50.0)  # smaller than any member's own distance to its waypoint
    out = impl(pos, swarm, waypoint, WAYPOINTS, radius, last, 2)
    np.testing.assert_array_equal(out, [1, 1, 2, 2])


@pytest.mark.parametrize("impl", [capture, capture_reference])
def test_capture_past_last_waypoint_ends_the_route(impl):
    pos = np.array([[0.0, 500.0, 50.0]])
    waypoint, last = np.array([2]), np.array([2])
    once = impl(pos, np.array([0]), waypoint, WAYPOINTS, np.array([10.0]), last, 1)
    assert once[0] == 3
    # a finished route stays finished and has no target
    assert impl(pos, np.array([0]), once, WAYPOINTS, np.array([10.0]), last, 1)[0] == 3
    t = _targets(targets, pos, np.array([0]), once, np.array([2]), last)
    assert np.isnan(t).all()


def test_compiled_matches_reference_on_random_routes():
    rng = np.random.default_rng(5)
    n, n_swarms = 400, 7
    wps = rng.uniform(-1000, 1000, (3 * n_swarms, 3))
    swarm = rng.integers(0, n_swarms, n)
    first = 3 * swarm
    last = first + 2
    waypoint = first + rng.integers(-1, 4, n)  # some before, inside and past their route
    waypoint = np.where(waypoint < first, -1, waypoint)
    pos = rng.uniform(-1000, 1000, (n, 3))
    origin = rng.uniform(-1000, 1000, (n_swarms, 3))[swarm]
    look = rng.choice([0.0, 150.0, 5000.0], n_swarms)[swarm]
    args = (pos, swarm, waypoint, wps, first, last, origin, look, n_swarms)
    np.testing.assert_allclose(targets(*args), targets_reference(*args), atol=1e-9)
    rejoin = rng.choice([np.inf, 50.0, 400.0], n_swarms)[swarm]
    pulled = targets(*args, rejoin=rejoin)
    np.testing.assert_allclose(pulled, targets_reference(*args, rejoin=rejoin), atol=1e-9)
    assert (np.abs(pulled - targets(*args)) > 1e-6).any(axis=1).sum() > n // 10
    radius = rng.uniform(100, 1500, n)
    a = capture(pos, swarm, waypoint, wps, radius, last, n_swarms)
    b = capture_reference(pos, swarm, waypoint, wps, radius, last, n_swarms)
    np.testing.assert_array_equal(a, b)
    assert (a != waypoint).any() and (a == waypoint).any()


def test_unit_velocity_matches_state_velocity():
    rng = np.random.default_rng(2)
    psi, gamma = rng.uniform(-np.pi, np.pi, 50), rng.uniform(-1.2, 1.2, 50)
    v = unit_velocity(psi, gamma)
    np.testing.assert_allclose(v, velocity(psi, gamma), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, rtol=1e-14)


def test_route_is_capture_then_targets():
    rng = np.random.default_rng(9)
    n, n_swarms = 60, 3
    wps = rng.uniform(-500, 500, (3 * n_swarms, 3))
    swarm = rng.integers(0, n_swarms, n)
    first, last = 3 * swarm, 3 * swarm + 2
    waypoint = first + rng.integers(0, 3, n)
    pos = rng.uniform(-500, 500, (n, 3))
    origin, look, radius = np.zeros((n, 3)), np.full(n, 100.0), np.full(n, 400.0)
    wp, tgt = route(pos, swarm, waypoint, wps, first, last, origin, look, radius, n_swarms)
    np.testing.assert_array_equal(wp, capture(pos, swarm, waypoint, wps, radius, last, n_swarms))
    np.testing.assert_allclose(
        tgt, targets(pos, swarm, wp, wps, first, last, origin, look, n_swarms), atol=1e-12
    )
    wr, tr = route_reference(pos, swarm, waypoint, wps, first, last, origin, look, radius, n_swarms)
    np.testing.assert_array_equal(wp, wr)
    np.testing.assert_allclose(tgt, tr, atol=1e-9)
    rejoin = np.full(n, 120.0)
    wp, tgt = route(
        pos, swarm, waypoint, wps, first, last, origin, look, radius, n_swarms, None, rejoin
    )
    wr, tr = route_reference(
        pos, swarm, waypoint, wps, first, last, origin, look, radius, n_swarms, None, rejoin
    )
    np.testing.assert_array_equal(wp, wr)
    np.testing.assert_allclose(tgt, tr, atol=1e-9)


@pytest.mark.parametrize("impl", [targets, targets_reference])
def test_a_holding_swarm_homes_on_its_last_waypoint_once_done(impl):
    # the test_direct_targets picture with UAV 4 (past the end of its route) holding, and UAV 3
    # (no route) holding: only a UAV whose route is done homes on its last waypoint
    pos = np.zeros((5, 3))
    swarm = np.array([0, 0, 1, 2, 0])
    waypoint = np.array([0, 1, 2, -1, 2])
    first = np.array([0, 0, 2, -1, 0])
    last = np.array([1, 1, 2, -1, 1])
    hold = np.array([True, False, True, True, True])
    args = (pos, swarm, waypoint, WAYPOINTS, first, last, np.zeros((5, 3)), np.zeros(5), 3)
    t = impl(*args, hold)
    np.testing.assert_array_equal(t[[0, 1, 2, 4]], WAYPOINTS[[0, 1, 2, 1]])
    assert np.isnan(t[3]).all()
    np.testing.assert_array_equal(impl(*args, None)[:3], t[:3])  # no hold: as before
    assert np.isnan(impl(*args, None)[4]).all()


def test_a_holding_swarm_loiters_at_its_destination():
    from swarmguard import build
    from swarmguard.scenario import parse_scenario
    from swarmguard.simulate import step

    ends = {}
    for hold in (True, False):
        # one UAV: homing alone steers (in a flock, the other rules can cancel a target behind)
        swarm = {"count": 1, "center": [0.0, 0.0, 100.0], "waypoints": [[400.0, 0.0, 100.0]],
                 "hold": hold}  # fmt: skip
        state, params = build(parse_scenario({"simulation": {"duration": 60.0}, "swarms": [swarm]}))
        for _ in range(1200):
            state = step(state, params)
        ends[hold] = np.linalg.norm(state.pos[:, :2].mean(axis=0) - [400.0, 0.0])
        assert (state.waypoint == 1).all()  # arrived either way
    assert ends[True] < 150.0 < ends[False]  # 60 s at 20 m/s: it would be far past


def _capture_time_from(clump: dict, lookahead: float, seed: int, t_max: float = 80.0) -> float:
    """Fly ``clump`` (``pos`` [n, 3] m, ``psi``, ``gamma`` [n] rad, ``waypoint`` [3] m) as one
    holding swarm homing on ``waypoint``: the time [s] its centroid comes inside the capture
    radius (inf: not within ``t_max``)."""
    import dataclasses

    from swarmguard import build
    from swarmguard.scenario import parse_scenario
    from swarmguard.simulate import step

    n = clump["pos"].shape[0]
    swarm = {"count": n, "spread": 300.0, "center": clump["pos"].mean(axis=0).tolist(),
             "waypoints": [clump["waypoint"].tolist()], "lookahead": lookahead, "hold": True}  # fmt: skip
    sim = {"duration": t_max, "seed": seed, "planar": True, "dt": 0.05}
    state, params = build(parse_scenario({"simulation": sim, "swarms": [swarm]}))
    state = dataclasses.replace(
        state, pos=clump["pos"].copy(), psi=clump["psi"].copy(), gamma=clump["gamma"].copy()
    )
    while state.t < t_max:
        state = step(state, params)
        if state.waypoint[0] > params.waypoint_last[0]:
            return state.t
    return np.inf


def test_a_spread_swarm_mills_beside_its_destination_on_point_homing_not_on_its_track():
    """Why generated swarms follow tracks (docs/model.md, "Returning to the planned track").
    ``tests/data/milling_clump.npz``: the 30 members of generated ``intruders`` encounter 400
    (seed 11, flown among encounters 400-499, member + filter, point homing) at t = 100 s, after
    the member mechanism opened the swarm: its centroid 116 m from its destination, its members
    in normal mode. It then circled outside the 100 m capture radius for 31 s. From that state,
    whatever the following rule's draws: point homing lets it mill, on a track it is straight in."""
    path = Path(__file__).parent / "data" / "milling_clump.npz"
    with np.load(path) as z:
        clump = {k: z[k] for k in ("pos", "psi", "gamma", "waypoint")}
    point = [_capture_time_from(clump, 0.0, seed) for seed in range(4)]
    track = [_capture_time_from(clump, 400.0, seed) for seed in range(4)]
    assert max(track) < 5.0, track  # 16 m to go: 2.1-2.2 s measured
    assert min(point) > 10.0, point  # 14.9-56.1 s measured over 8 draws


def _straggler_offsets(rejoin: float | None, t_end: float = 100.0) -> np.ndarray:
    """A swarm of 30 on a track east with 4 members put 1,200 m to its north (beyond detection of
    the rest, so cohesion cannot reach them): the 4 members' offsets [m] across the track from
    the centroid after ``t_end`` s."""
    import dataclasses

    from swarmguard import build
    from swarmguard.scenario import parse_scenario
    from swarmguard.simulate import step

    swarm = {"count": 30, "spread": 300.0, "center": [0.0, 0.0, 100.0],
             "waypoints": [[5000.0, 0.0, 100.0]], "lookahead": 400.0, "rejoin_radius": rejoin}  # fmt: skip
    sim = {"duration": t_end, "seed": 3, "planar": True}
    state, params = build(parse_scenario({"simulation": sim, "swarms": [swarm]}))
    pos = state.pos.copy()
    pos[:4, 1] += 1200.0
    state = dataclasses.replace(state, pos=pos, psi=np.zeros(30))
    while state.t < t_end - 1e-9:
        state = step(state, params)
    return state.pos[:4, 1] - state.pos[:, 1].mean()


def test_stragglers_rejoin_their_swarm_on_a_track_only_with_a_rejoin_radius():
    # at constant speed a member that turns back toward its swarm falls behind it (measured: about
    # 480 m here); across the track it closes up only with a rejoin radius
    kept = _straggler_offsets(None)
    back = _straggler_offsets(250.0)
    assert (kept > 300.0).all()  # parallel to the centroid's line: most of the offset persists
    assert (np.abs(back) < 150.0).all()
