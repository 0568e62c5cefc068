"""The simulator step: compiled vs reference backend, determinism, partner draws, tiny swarms."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarmguard
from swarmguard.rules.following import draw_partners
from swarmguard.scenario import parse_scenario
from swarmguard.simulate import step
from swarmguard.state import SwarmState

FIELDS = ("pos", "psi", "gamma", "speed", "swarm", "waypoint", "partner")


@pytest.fixture
def one_thread():
    """Run the parallel kernels on one thread (restored afterwards).

    Long compiled runs use it only for speed: on a loaded or sandboxed machine each multi-threaded
    kernel launch can cost milliseconds. ``test_result_does_not_depend_on_thread_count`` checks
    that one thread gives bit-for-bit the multi-threaded result.
    """
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


def built(name: str, **overrides):
    return swarmguard.build(swarmguard.load_scenario(name, overrides or None))


def tiny(count: int, **swarm):
    sc = parse_scenario(
        {"simulation": {"duration": 10.0, "seed": 4}, "swarms": [{"count": count, **swarm}]}
    )
    return swarmguard.build(sc)


def assert_states_close(a: SwarmState, b: SwarmState, atol: float = 1e-9):
    assert a.step == b.step
    assert a.t == pytest.approx(b.t, abs=1e-12)
    np.testing.assert_allclose(a.pos, b.pos, rtol=0, atol=atol)
    np.testing.assert_allclose(np.angle(np.exp(1j * (a.psi - b.psi))), 0.0, atol=atol)
    np.testing.assert_allclose(a.gamma, b.gamma, atol=atol)
    np.testing.assert_array_equal(a.waypoint, b.waypoint)
    np.testing.assert_array_equal(a.partner, b.partner)


# --------------------------------------------------------------------------------------------------
# compiled vs reference


@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        ("single-swarm", {}),
        ("two-swarms", {}),
        ("single-swarm", {"simulation.planar": False}),
        # a short redraw interval, so partners are redrawn inside the 20 steps
        ("two-swarms", {"simulation.follow_redraw": 0.25, "simulation.max_neighbors": 3}),
    ],
)
def test_compiled_matches_reference(name, overrides):
    state, params = built(name, **overrides)
    a = b = state
    turned = 0.0
    for _ in range(20):
        a = step(a, params, backend="compiled")
        b = step(b, params, backend="reference")
        assert_states_close(a, b)
        turned = max(turned, float(np.abs(np.angle(np.exp(1j * (a.psi - state.psi)))).max()))
    assert turned > 1e-3  # the rules did steer: the comparison is not of straight lines only
    assert a.step == 20
    assert a.t == pytest.approx(20 * params.dt)


def test_compiled_matches_reference_through_a_waypoint(one_thread):
    # start next to the first waypoint so the route advances inside the comparison window
    state, params = built("two-swarms")
    shift = params.waypoints[0] - state.pos[state.swarm == 0].mean(axis=0)
    shift[0] -= 120.0
    pos = state.pos.copy()
    pos[state.swarm == 0] += shift
    state = state.evolve(pos=pos, psi=np.zeros(state.n))
    a = b = state
    for _ in range(30):
        a = step(a, params, backend="compiled")
        b = step(b, params, backend="reference")
        assert_states_close(a, b)
    assert np.any(a.waypoint[state.swarm == 0] == 1)  # some UAVs moved on to the next waypoint


def test_compiled_matches_reference_symmetric_formation():
    # UAV 0 between two mates at equal range: which one is "nearest" (following) must not depend
    # on the backend. Fails while knn_reference orders tied neighbours differently from knn.
    state, params = tiny(3)
    state = state.evolve(
        pos=np.array([[0.0, 0.0, 100.0], [100.0, 0.0, 100.0], [-100.0, 0.0, 100.0]]),
        psi=np.full(3, np.pi / 2),
        partner=np.array([-1, -1, -1]),
    )
    a = step(state, params, backend="compiled")
    b = step(state, params, backend="reference")
    assert_states_close(a, b)


def test_unknown_backend_and_bad_weights_raise():
    state, params = built("single-swarm")
    with pytest.raises(ValueError, match="backend"):
        step(state, params, backend="gpu")
    with pytest.raises(ValueError, match="weights"):
        step(state, params.evolve(weights=params.weights[:, :3]))


def test_step_is_pure():
    state, params = built("single-swarm")
    before = {f: getattr(state, f).copy() for f in FIELDS}
    new = step(state, params)
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(state, f), before[f])
    assert state.step == 0
    assert new.step == 1
    assert not np.array_equal(new.pos, state.pos)


# --------------------------------------------------------------------------------------------------
# determinism


def run_steps(name: str, n: int, seed: int):
    state, params = built(name, **{"simulation.seed": seed})
    for _ in range(n):
        state = step(state, params)
    return state


@pytest.mark.parametrize("name", ["single-swarm", "two-swarms"])
def test_runs_are_bitwise_reproducible(name, one_thread):
    a = run_steps(name, 200, 5)
    b = run_steps(name, 200, 5)
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype
        assert x.tobytes() == y.tobytes(), f
    assert a.t == b.t
    assert a.step == b.step == 200


@pytest.mark.parametrize("name", ["single-swarm", "two-swarms"])
def test_build_is_deterministic_in_the_seed(name):
    s1, p1 = built(name, **{"simulation.seed": 3})
    s2, p2 = built(name, **{"simulation.seed": 3})
    s3, _ = built(name, **{"simulation.seed": 4})
    for f in FIELDS:
        assert getattr(s1, f).tobytes() == getattr(s2, f).tobytes()
    np.testing.assert_array_equal(p1.weights, p2.weights)
    assert not np.array_equal(s1.pos, s3.pos)
    assert not np.array_equal(s1.psi, s3.psi)
    np.testing.assert_array_equal(s1.swarm, s3.swarm)


def test_result_does_not_depend_on_thread_count():
    # parallel kernels must not race: all threads vs one thread, bit for bit
    before = numba.get_num_threads()
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    try:
        many = run_steps("two-swarms", 20, 5)
        numba.set_num_threads(1)
        one = run_steps("two-swarms", 20, 5)
    finally:
        numba.set_num_threads(before)
    for f in FIELDS:
        assert getattr(many, f).tobytes() == getattr(one, f).tobytes(), f


def test_different_seeds_give_different_runs(one_thread):
    a = run_steps("single-swarm", 50, 1)
    b = run_steps("single-swarm", 50, 2)
    assert not np.array_equal(a.pos, b.pos)


# --------------------------------------------------------------------------------------------------
# partner draws


@st.composite
def swarm_ids(draw):
    sizes = draw(st.lists(st.integers(0, 12), min_size=1, max_size=6))
    ids = np.repeat(np.arange(len(sizes)), sizes)
    perm = draw(st.permutations(range(ids.size)))
    return ids[np.asarray(perm, dtype=np.int64)] if ids.size else ids.astype(np.int64)


@settings(max_examples=100, deadline=None)
@given(swarm=swarm_ids(), seed=st.integers(0, 2**63 - 1), d=st.integers(0, 10**6))
def test_draw_partners_properties(swarm, seed, d):
    swarm = swarm.astype(np.int64)
    p = draw_partners(swarm, seed, d)
    n = swarm.size
    assert p.shape == (n,)
    assert p.dtype == np.int64
    counts = np.bincount(swarm, minlength=1) if n else np.zeros(1, dtype=np.int64)
    alone = counts[swarm] == 1
    np.testing.assert_array_equal(p[alone], -1)
    q = p[~alone]
    assert np.all((q >= 0) & (q < n))
    assert not np.any(q == np.flatnonzero(~alone))  # never oneself
    np.testing.assert_array_equal(swarm[q], swarm[~alone])  # always within the swarm
    np.testing.assert_array_equal(draw_partners(swarm, seed, d), p)  # deterministic


def test_draw_partners_empty_and_single():
    assert draw_partners(np.empty(0, dtype=np.int64), 0, 0).shape == (0,)
    np.testing.assert_array_equal(draw_partners(np.array([0]), 1, 2), [-1])
    np.testing.assert_array_equal(draw_partners(np.array([0, 1, 1, 2]), 1, 2), [-1, 2, 1, -1])
    np.testing.assert_array_equal(draw_partners(np.array([0, 0]), 9, 9), [1, 0])


def test_draw_partners_changes_with_seed_and_draw():
    swarm = np.zeros(40, dtype=np.int64)
    base = draw_partners(swarm, 1, 1)
    assert not np.array_equal(base, draw_partners(swarm, 1, 2))
    assert not np.array_equal(base, draw_partners(swarm, 2, 1))


def test_draw_partners_is_uniform_over_the_others():
    # a swarm of 5 (interleaved with a swarm of 3): each of the 4 others is drawn ~1/4 of the time
    swarm = np.array([0, 1, 0, 1, 0, 1, 0, 0])
    members0 = np.flatnonzero(swarm == 0)
    draws = np.array([draw_partners(swarm, 7, d) for d in range(4000)])
    for i in members0:
        others = members0[members0 != i]
        freq = np.array([(draws[:, i] == j).mean() for j in others])
        assert np.isin(draws[:, i], others).all()
        np.testing.assert_allclose(freq, 0.25, atol=0.04)
    for i in np.flatnonzero(swarm == 1):
        others = np.flatnonzero((swarm == 1) & (np.arange(8) != i))
        freq = np.array([(draws[:, i] == j).mean() for j in others])
        np.testing.assert_allclose(freq, 0.5, atol=0.05)


def test_partners_are_redrawn_on_schedule(one_thread):
    state, params = built("single-swarm", **{"simulation.follow_redraw": 0.25})
    assert params.follow_redraw_steps == 5
    partners = [state.partner]
    for _ in range(10):
        state = step(state, params)
        partners.append(state.partner)
    for k in range(1, 11):
        if k % 5:
            np.testing.assert_array_equal(partners[k], partners[k - 1])
        else:
            np.testing.assert_array_equal(
                partners[k], draw_partners(state.swarm, params.seed, k // 5)
            )
    assert not np.array_equal(partners[5], partners[0])


# --------------------------------------------------------------------------------------------------
# tiny swarms


@pytest.mark.parametrize("backend", ["compiled", "reference"])
@pytest.mark.parametrize("planar", [True, False])
def test_single_uav_without_target_flies_straight(backend, planar, one_thread):
    sc = parse_scenario(
        {
            "simulation": {"duration": 10.0, "seed": 4, "planar": planar},
            "swarms": [{"count": 1, "heading_deg": 30.0}],
        }
    )
    state, params = swarmguard.build(sc)
    assert state.n == 1
    assert state.partner.tolist() == [-1]
    start = state
    for _ in range(100):
        state = step(state, params, backend=backend)
    np.testing.assert_array_equal(state.psi, start.psi)
    np.testing.assert_array_equal(state.gamma, start.gamma)
    assert state.psi[0] == pytest.approx(np.radians(30.0))
    travelled = 100 * params.dt * start.speed[0]
    expected = start.pos[0] + travelled * np.array(
        [np.cos(start.psi[0]), np.sin(start.psi[0]), 0.0]
    )
    np.testing.assert_allclose(state.pos[0], expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_single_uav_with_target_homes(backend, one_thread):
    state, params = tiny(1, waypoints=[[2000.0, 2000.0, 100.0]])
    d0 = np.linalg.norm(state.pos[0] - params.waypoints[0])
    for _ in range(200):
        state = step(state, params, backend=backend)
    d1 = np.linalg.norm(state.pos[0] - params.waypoints[0])
    assert d1 < d0 - 0.9 * 200 * params.dt * state.speed[0]
    los = params.waypoints[0] - state.pos[0]
    assert state.psi[0] == pytest.approx(np.arctan2(los[1], los[0]), abs=1e-2)


def test_two_uav_swarm(one_thread):
    state, params = tiny(2, spread=200.0)
    assert state.partner.tolist() == [1, 0]
    a = b = state
    gap = [np.linalg.norm(state.pos[0] - state.pos[1])]
    for _ in range(100):
        a = step(a, params, backend="compiled")
        b = step(b, params, backend="reference")
        assert_states_close(a, b)
        assert a.partner.tolist() == [1, 0]
        assert np.all(np.isfinite(a.pos))
        gap.append(np.linalg.norm(a.pos[0] - a.pos[1]))
    gap = np.array(gap)
    # cohesion / following / alliance pull the pair together from their start (well outside the
    # 60 m minimum interval, so dispersion does not push back): the gap shrinks at every step...
    assert gap[0] > 2 * params.min_interval[0]
    assert (np.diff(gap) < 0).all()
    # ...and by a fifth of what the two flew in 5 s at 20 m/s (2 x 100 m) at least
    assert gap[-1] < gap[0] - 0.2 * 2 * state.speed[0] * 100 * params.dt
    assert gap.min() > params.collision_radius[0]


def test_two_uavs_too_close_disperse():
    state, params = tiny(2, spread=200.0)
    pos = np.array([[0.0, 0.0, 100.0], [20.0, 0.0, 100.0]])
    state = state.evolve(pos=pos, psi=np.array([np.pi / 2, np.pi / 2]))
    new = step(state, params)
    # dispersion dominates: UAV 0 turns away (west, psi grows), UAV 1 turns east (psi shrinks)
    assert new.psi[0] > np.pi / 2
    assert new.psi[1] < np.pi / 2
