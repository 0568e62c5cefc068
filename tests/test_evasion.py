"""The evasion rule (seed eqs 28-32), the mechanisms (seed 3.1-3.2) and scripted intruders."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmguard import build, load_scenario, simulate, step
from swarmguard.mechanisms import decide
from swarmguard.neighbors import OTHER, SAME, knn
from swarmguard.rules import Sense, rule
from swarmguard.rules.evasion import GAIN_MAX, MISS_FACTOR
from swarmguard.state import velocity

EVASION = rule("evasion")


def sense(
    pos, psi, swarm, speed=20.0, evasion=150.0, rc=5.0, common=False, detection=500.0, target=None
):
    pos = np.asarray(pos, dtype=float)
    n = pos.shape[0]
    target = np.full((n, 3), np.nan) if target is None else np.asarray(target, dtype=float)

    def full(v, dtype=float):
        return np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=dtype), (n,)))

    psi, gamma, swarm = full(psi), np.zeros(n), full(swarm, np.int64)
    return Sense(
        pos=pos, vel=velocity(psi, gamma), psi=psi, gamma=gamma, swarm=swarm,
        mates=knn(pos, swarm, detection, 8, SAME), target=target,
        partner=full(-1, np.int64), min_interval=full(60.0), collision_radius=full(rc),
        speed=full(speed), threats=knn(pos, swarm, detection, 8, OTHER), common=full(common, bool),
        evasion_distance=full(evasion), gamma_max=full(0.5),
    )  # fmt: skip


@pytest.mark.parametrize("impl", ["fn", "reference"])
def test_head_on_both_turn_right(impl):
    # UAV 0 flies east, UAV 1 flies west straight at it, 100 m apart
    s = sense([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]], [0.0, math.pi], [0, 1])
    out = getattr(EVASION, impl)(s)
    assert out.active.all()
    assert math.sin(out.psi[0]) < 0  # east-bound turns to the south: right
    assert math.sin(out.psi[1]) > 0  # west-bound turns to the north: its right
    # gain of eq. 32: (D_e - d) / (d - R_c) = 50 / 95
    np.testing.assert_allclose(out.gain, 50.0 / 95.0, rtol=1e-12)


@pytest.mark.parametrize("impl", ["fn", "reference"])
def test_the_chosen_heading_clears_the_miss_distance(impl):
    s = sense([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]], [0.0, math.pi], [0, 1])
    out = getattr(EVASION, impl)(s)
    # flying the evasive heading against the other's current velocity misses by >= R_s
    u = np.array([math.cos(out.psi[0]), math.sin(out.psi[0]), 0.0]) * 20.0
    r = s.pos[1] - s.pos[0]
    w = s.vel[1] * 20.0 - u
    t = -(r @ w) / (w @ w)
    assert np.linalg.norm(r + w * max(t, 0.0)) >= MISS_FACTOR * 5.0 - 1e-9


@pytest.mark.parametrize("impl", ["fn", "reference"])
def test_receding_or_distant_threats_are_ignored(impl):
    # a threat behind and flying away, and one beyond the evasion distance on a collision course
    s = sense(
        [[0.0, 0.0, 0.0], [-60.0, 0.0, 0.0], [1000.0, 3000.0, 0.0], [1200.0, 3000.0, 0.0]],
        [0.0, math.pi, 0.0, math.pi], [0, 1, 2, 3],
    )  # fmt: skip
    out = getattr(EVASION, impl)(s)
    assert not out.active.any()
    np.testing.assert_array_equal(out.psi, s.psi)


@pytest.mark.parametrize("impl", ["fn", "reference"])
def test_gain_is_capped_inside_the_collision_radius(impl):
    s = sense([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0]], [0.0, math.pi], [0, 1])
    assert (getattr(EVASION, impl)(s).gain == GAIN_MAX).all()


@pytest.mark.parametrize("impl", ["fn", "reference"])
def test_gain_is_floored_at_one_when_no_heading_is_conflict_free(impl):
    # eight threats on a ring 140 m out, all converging; with R_c = 30 m the required miss
    # R_s = 120 m cannot be met on any candidate heading. Eq. 32 alone would give (150 - 140) /
    # (140 - 30) = 0.09; the floor (docs/model.md §5) evades at full weight instead. With
    # R_c = 5 m a conflict-free heading exists and the gain is eq. 32's.
    ang = np.arange(8) * math.pi / 4
    pos = [[0.0, 0.0, 0.0]] + [[140 * math.cos(a), 140 * math.sin(a), 0.0] for a in ang]
    psi = [0.0, *(ang + math.pi)]
    boxed = getattr(EVASION, impl)(sense(pos, psi, range(9), rc=30.0))
    assert boxed.active[0] and boxed.gain[0] == 1.0
    free = getattr(EVASION, impl)(sense(pos, psi, range(9), rc=5.0))
    assert free.active[0]
    np.testing.assert_allclose(free.gain[0], 10.0 / 135.0, rtol=1e-12)


@pytest.mark.parametrize("impl", ["fn", "reference"])
def test_common_picture_turns_the_whole_swarm(impl):
    # swarm 0: a threatened member ahead of a threat and a member far from it
    pos = [[0.0, 0.0, 0.0], [0.0, 400.0, 0.0], [100.0, 0.0, 0.0]]
    psi = [0.0, 0.0, math.pi]
    own = getattr(EVASION, impl)(sense(pos, psi, [0, 0, 1], detection=300.0))
    assert own.active[0] and not own.active[1]
    shared = getattr(EVASION, impl)(sense(pos, psi, [0, 0, 1], common=True, detection=300.0))
    assert shared.active[1]
    assert shared.psi[1] == pytest.approx(shared.psi[0], abs=1e-12)
    assert shared.gain[1] == 1.0


def _crossing(mechanism):
    sc = load_scenario("crossing")
    raw = sc.model_dump()
    for s in raw["swarms"]:
        s["mechanism"] = mechanism
    from swarmguard.scenario import parse_scenario

    return build(parse_scenario(raw))


def test_decide_switches_weights_and_interval():
    state, params = _crossing("member")
    far = knn(state.pos, state.swarm, params.detection, 12, OTHER)
    d = decide(state.swarm, far, params)  # swarms start 2 km apart: nothing detected
    np.testing.assert_array_equal(d.weights, params.weights)
    assert (d.mode == 0).all()
    # move swarm 2 next to swarm 1: detected and inside the extended distance
    pos = state.pos.copy()
    two = state.swarm == 1
    pos[two] += pos[~two].mean(axis=0) - pos[two].mean(axis=0) + [0.0, 200.0, 0.0]
    near = knn(pos, state.swarm, params.detection, 12, OTHER)
    d = decide(state.swarm, near, params)
    np.testing.assert_array_equal(d.weights, params.weights_member)
    np.testing.assert_array_equal(d.min_interval, params.expanded_interval)
    assert (d.mode == 3).all() and not d.common.any()
    # members holding on their destination keep the member weights but not the wider interval
    held = np.arange(state.n) % 3 == 0
    d = decide(state.swarm, near, params, held)
    np.testing.assert_array_equal(d.weights, params.weights_member)
    np.testing.assert_array_equal(d.min_interval[held], params.min_interval[held])
    np.testing.assert_array_equal(d.min_interval[~held], params.expanded_interval[~held])
    assert (d.mode[held] == 2).all() and (d.mode[~held] == 3).all()
    _, p_over = _crossing("overall")
    d = decide(state.swarm, near, p_over)
    np.testing.assert_array_equal(d.weights, p_over.weights_overall)
    np.testing.assert_array_equal(d.min_interval, p_over.min_interval)
    assert d.common.all() and (d.mode == 1).all()


def test_a_threat_that_holds_does_not_open_the_swarm():
    # (34) opens a swarm so that a threat can pass through it; a swarm that holds on its
    # destination passes through nobody (turns encounter 478, fifteenth session: a swarm kept open
    # for 45 s by one holding within its extended distance arrived after its encounter's end)
    from swarmguard.mechanisms import decide_reference

    state, params = _crossing("member")
    pos = state.pos.copy()
    two = state.swarm == 1
    pos[two] += pos[~two].mean(axis=0) - pos[two].mean(axis=0) + [0.0, 200.0, 0.0]
    near = knn(pos, state.swarm, params.detection, 12, OTHER)
    one = ~two
    assert (near.dist[one, 0] < params.extended[one]).any()
    for decide_fn in (decide, decide_reference):
        d = decide_fn(state.swarm, near, params, two)  # swarm 2 holds
        assert (d.mode[one] == 2).all()  # member weights, evading, but not opened
        np.testing.assert_array_equal(d.weights[one], params.weights_member[one])
        np.testing.assert_array_equal(d.min_interval[one], params.min_interval[one])
        # one member of swarm 2 still on its way, the nearest threat of a member of swarm 1
        # inside the extended distance: swarm 1 opens again
        i = int(np.flatnonzero(one & (near.dist[:, 0] < params.extended))[0])
        flying = two.copy()
        flying[near.idx[i, 0]] = False
        d = decide_fn(state.swarm, near, params, flying)
        assert (d.mode[one] == 3).all()
        np.testing.assert_array_equal(d.min_interval[one], params.expanded_interval[one])


def test_compiled_decide_matches_its_numpy_twin():
    from swarmguard.mechanisms import decide_reference

    state, params = _crossing("member")
    rng = np.random.default_rng(11)
    n = state.n
    # mixed mechanisms per UAV's swarm, and a random threat picture
    mech = np.where(state.swarm == 0, 1, 2).astype(np.int8)
    params = params.evolve(mechanism=mech)
    for trial in range(20):
        idx = np.where(rng.random((n, 3)) < 0.2 * (trial % 3), rng.integers(0, n, (n, 3)), -1)
        dist = np.where(idx >= 0, rng.uniform(0, 500, (n, 3)), np.inf)
        threats = type(knn(state.pos, state.swarm, 1.0, 3, OTHER))(idx, dist, (idx >= 0).sum(1))
        held = None if trial % 2 else rng.random(n) < 0.3
        got, want = (
            decide(state.swarm, threats, params, held),
            decide_reference(state.swarm, threats, params, held),
        )
        for field in ("weights", "min_interval", "common", "mode"):
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field), err_msg=field)


def test_scripted_rates_match_their_numpy_twin():
    from swarmguard.intruders import scripted_rates, scripted_rates_reference

    scripted = np.array([False, True, True, True, False])
    rate = np.array([0.0, 0.2, -0.3, 0.1, 0.0])
    window = np.array([[0, 0], [2.0, 5.0], [0.0, np.inf], [5.0, 5.0], [0, 0]])
    for t in (0.0, 1.99, 2.0, 4.99, 5.0, 1e9):  # window edges: start in, end out
        got = scripted_rates(t, scripted, rate, window)
        np.testing.assert_array_equal(got, scripted_rates_reference(t, scripted, rate, window))
        assert np.isnan(got[~scripted]).all()
    np.testing.assert_array_equal(
        scripted_rates(2.0, scripted, rate, window)[1:4], [0.2, -0.3, 0.0]
    )


def test_scripted_intruder_flies_its_track_and_turn():
    sc = load_scenario(
        "intruder", {"simulation.duration": 10.0, "intruders": [
            {"name": "x", "start": [0.0, 5000.0, 100.0], "heading_deg": 0.0, "speed": 25.0,
             "turn_rate_deg_s": 10.0, "turn_start": 2.0, "turn_end": 5.0}
        ]},
    )  # fmt: skip
    state, params = build(sc)
    k = int(np.flatnonzero(params.scripted)[0])
    run = simulate(state, params, 200, record_every=1)
    psi = np.degrees(run.frames_psi[:, k])
    t = run.frames_t
    assert np.allclose(psi[t <= 2.0], 0.0)
    assert psi[np.isclose(t, 5.0)][0] == pytest.approx(30.0, abs=0.6)
    assert np.allclose(psi[t >= 5.05], psi[np.isclose(t, 5.05)][0])
    # straight and at its own speed
    step_len = np.linalg.norm(np.diff(run.frames_pos[:, k], axis=0), axis=1)
    np.testing.assert_allclose(step_len, 25.0 * 0.05, rtol=1e-9)


def test_compiled_and_reference_step_agree_in_an_encounter():
    state, params = _crossing("overall")
    pos = state.pos.copy()
    two = state.swarm == 1
    pos[two] += pos[~two].mean(axis=0) - pos[two].mean(axis=0) + [300.0, -300.0, 0.0]
    s = state.evolve(pos=pos)
    for _ in range(40):
        a, b = step(s, params), step(s, params, backend="reference")
        np.testing.assert_allclose(a.pos, b.pos, atol=1e-9)
        np.testing.assert_array_equal(a.mode, b.mode)
        s = a
    assert (s.mode == 1).any()


def test_compiled_evasion_matches_its_numpy_twin_on_random_pictures():
    # the guard band and the closest-approach test (issue 11), kernel against its oracle
    rng = np.random.default_rng(11)
    n = 400
    pos = np.c_[rng.uniform(0, 600, (n, 2)), rng.uniform(90, 110, n)]
    # half the UAVs with a route target (the preferred heading), half without
    target = pos + rng.normal(0.0, 300.0, (n, 3))
    target[rng.random(n) < 0.5] = np.nan
    s = sense(pos, rng.uniform(-np.pi, np.pi, n), rng.integers(0, 4, n), target=target)
    a, b = EVASION.fn(s), EVASION.reference(s)
    np.testing.assert_array_equal(a.active, b.active)
    assert 50 < a.active.sum() < n
    # the route preference changed some choices, so the oracle checked that path too
    plain = EVASION.fn(sense(pos, s.psi, s.swarm))
    assert (np.abs(plain.psi - a.psi) > 1e-9).sum() > 5
    np.testing.assert_allclose(a.psi, b.psi, atol=1e-12)
    np.testing.assert_allclose(a.gamma, b.gamma, atol=1e-12)
    np.testing.assert_allclose(a.gain, b.gain, rtol=1e-12)


@pytest.mark.parametrize("impl", ["fn", "reference"])
def test_the_guard_band_keeps_evading_just_outside_the_cone(impl):
    # a threat whose cone the current heading just clears is still evaded (the heading's band
    # touches the cone), and the evasive heading's whole band is clear of it
    from swarmguard.rules.evasion import STEP

    rs = MISS_FACTOR * 5.0
    # head-on 120 m ahead, offset so that the current heading passes at about 22 m: just clear
    s = sense([[0.0, 0.0, 0.0], [120.0, rs + 2.0, 0.0]], [0.0, math.pi], [0, 1])
    out = getattr(EVASION, impl)(s)
    assert out.active[0]
    # the new heading is clear of the band: at +-STEP it still passes outside R_s
    for d in (-STEP, 0.0, STEP):
        pc = out.psi[0] + d
        r, w = (
            np.array([120.0, rs + 2.0]),
            np.array([-20.0 - 20 * math.cos(pc), -20 * math.sin(pc)]),
        )
        t = min(-(r @ w) / (w @ w), 20.0)
        assert (r @ w) >= 0 or np.linalg.norm(r + w * t) >= rs


def _lone_pair(angle_deg: float):
    from swarmguard.scenario.load import parse_scenario

    a, length = math.radians(angle_deg / 2), 3000.0
    sw = []
    for sgn, name in ((1, "a"), (-1, "b")):
        sw.append({
            "name": name, "count": 1, "center": [0.0, sgn * length * math.tan(a), 100.0],
            "spread": 1.0, "heading_deg": -sgn * angle_deg / 2, "heading_spread_deg": 0.0,
            "waypoints": [[2 * length, -sgn * length * math.tan(a), 100.0]],
            "capture_radius": 150.0, "lookahead": 400.0, "mechanism": "member",
        })  # fmt: skip
    sim = {"duration": 150.0, "dt": 0.05, "seed": 1, "planar": True, "record_interval": 5.0}
    return parse_scenario({"name": "lone", "simulation": sim, "swarms": sw}, "test")


@pytest.mark.parametrize("angle", [2.0, 4.0])
def test_shallow_convergence_stays_clear(angle):
    # issue 11: two UAVs of different swarms converging at a shallow angle closed to 6 m (2 deg)
    # and 11 m (4 deg): the conflict was seen only once t* < 20 s, and the heading chattered on
    # the cone's boundary. Now they stay outside the miss distance R_s = 20 m.
    state, params = build(_lone_pair(angle))
    run = simulate(state, params, 3000, 100, 4)
    assert run.summary()["min_separation_across_m"] > MISS_FACTOR * 5.0


def _overtaking(target_bearing, common=False):
    # UAV 0 flies east at 20 m/s and overtakes UAV 1 (another swarm, east at 10 m/s), 5 m to its
    # left: a conflict with traffic the same way. Its route target lies at ``target_bearing``.
    t = 500.0 * np.array([math.cos(target_bearing), math.sin(target_bearing), 0.0])
    s = sense(
        [[0.0, 0.0, 0.0], [60.0, 5.0, 0.0]], [0.0, 0.0], [0, 1], target=[t, [np.nan] * 3],
        common=common,
    )  # fmt: skip
    s.speed[1] = 10.0
    return s


@pytest.mark.parametrize("impl", ["fn", "reference"])
def test_traffic_the_same_way_is_resolved_toward_the_route(impl):
    # without a route: the seed's right turn; with the route to the north-east: a left turn
    plain = getattr(EVASION, impl)(_overtaking(math.nan))
    routed = getattr(EVASION, impl)(_overtaking(math.radians(45.0)))
    assert plain.active[0] and routed.active[0]
    assert math.sin(plain.psi[0]) < 0 < math.sin(routed.psi[0])
    # and the route-side heading is conflict-free: it misses by at least R_s
    s = _overtaking(math.radians(45.0))
    u = np.array([math.cos(routed.psi[0]), math.sin(routed.psi[0]), 0.0]) * 20.0
    r, w = s.pos[1] - s.pos[0], s.vel[1] * 10.0 - u
    t = min(max(-(r @ w) / (w @ w), 0.0), 20.0)
    assert np.linalg.norm(r + w * t) >= MISS_FACTOR * 5.0 - 1e-9


@pytest.mark.parametrize("impl", ["fn", "reference"])
def test_opposing_traffic_turns_right_whatever_the_route(impl):
    # head-on, with UAV 0's route to the north-east (its left): it still turns right
    t = [[500.0, 500.0, 0.0], [-500.0, -500.0, 0.0]]
    s = sense([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]], [0.0, math.pi], [0, 1], target=t)
    out = getattr(EVASION, impl)(s)
    assert out.active.all()
    assert math.sin(out.psi[0]) < 0 < math.sin(out.psi[1])


@pytest.mark.parametrize("impl", ["fn", "reference"])
def test_the_overall_common_picture_keeps_the_seed_order(impl):
    # the same overtaking conflict in the overall mechanism's common picture: the right turn
    out = getattr(EVASION, impl)(_overtaking(math.radians(45.0), common=True))
    assert out.active[0] and math.sin(out.psi[0]) < 0


def _holding_scale(two: bool, seed: int, t_end: float = 150.0) -> tuple[float, bool]:
    """One swarm of 10 (member mechanism) flying to hold 225 m west of the origin, alone or with
    a second swarm holding 225 m east of it (450 m apart: in sight). Returns the first swarm's
    mean member-centroid distance [m] over the last 30 s, and whether a holding member ever
    flew the expanded interval (mode 3)."""
    from swarmguard.scenario import parse_scenario

    swarms = []
    for k, (x, wx) in enumerate([(-600.0, -225.0), (600.0, 225.0)][: 2 if two else 1]):
        swarms.append({
            "name": f"s{k}", "count": 10, "spread": 150.0, "center": [x, 0.0, 100.0],
            "heading_deg": 180.0 if x > 0 else 0.0, "waypoints": [[wx, 0.0, 100.0]],
            "mechanism": "member", "hold": True, "lookahead": 400.0,
        })  # fmt: skip
    sim = {"duration": t_end, "seed": seed, "planar": True}
    state, params = build(parse_scenario({"simulation": sim, "swarms": swarms}))
    scales, opened = [], False
    last = params.waypoint_last
    while state.t < t_end - 1e-9:
        state = step(state, params)
        held = (last >= 0) & (state.waypoint == last + 1)
        opened |= bool((state.mode[held] == 3).any())
        if state.t > t_end - 30.0:
            m = state.swarm == 0
            c = state.pos[m].mean(axis=0)
            scales.append(float(np.linalg.norm(state.pos[m] - c, axis=1).mean()))
    return float(np.mean(scales)), opened


def test_swarms_holding_in_sight_of_each_other_do_not_stay_open():
    # before the hold case, each swarm kept the other in sight and flew the expanded interval
    # for as long as it held: 1.7-3.2x its scale alone (seeds 1-3)
    from swarmguard.experiments.encounters import STRANDED_FACTOR

    ratios = []
    for seed in (1, 2, 3):
        alone, _ = _holding_scale(False, seed)
        pair, opened = _holding_scale(True, seed)
        assert not opened
        ratios.append(pair / alone)
    assert np.mean(ratios) < STRANDED_FACTOR
