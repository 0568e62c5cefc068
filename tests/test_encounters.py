"""The encounter generator and its experiment: determinism, valid scenarios, every family a real
conflict without evasion, and the per-encounter measures against hand-built cases."""

from __future__ import annotations

import numpy as np
import pytest

from swarmguard.encounters import DETECTION, FAMILIES, GeneratedEncounter, generate
from swarmguard.experiments import encounters as ge
from swarmguard.metrics import stranded, wilson_interval
from swarmguard.scenario import parse_scenario


def test_same_seed_same_encounters():
    for family in FAMILIES:
        a, b = generate(family, 6, seed=4), generate(family, 6, seed=4)
        assert a == b
        assert generate(family, 3, seed=4, start=3) == a[3:]  # independent of n and start
        assert generate(family, 6, seed=5) != a


def test_every_encounter_is_a_valid_scenario():
    for family in FAMILIES:
        for e in generate(family, 10, seed=1):
            sc = parse_scenario(e.scenario("member", "off"))
            assert sc.simulation.planar == (family != "3d")
            assert all(s.mechanism == "member" for s in sc.swarms)
            assert all(s.lookahead == 400.0 for s in sc.swarms)  # on tracks (docs/model.md)
            for s in sc.swarms:  # stragglers rejoin beyond 1.5x the formation's half-width
                assert s.rejoin_radius == pytest.approx(1.5 * s.spread / 2, abs=1e-3)
            if family == "alone":
                assert len(sc.swarms) == 1 and not sc.intruders
            else:
                assert len(sc.swarms) + len(sc.intruders) >= 2


def test_family_ranges():
    conv = generate("converging", 30)
    assert {len(e.swarms) for e in conv} <= {2, 3, 4, 5}
    sizes = [s["count"] for e in generate("sizes", 40) for s in e.swarms]
    assert min(sizes) >= 8 and max(sizes) <= 100 and max(sizes) > 60
    intr = generate("intruders", 40)
    assert {len(e.intruders) for e in intr} == {0, 1, 2, 3}
    assert any(i["speed"] > 20 for e in intr for i in e.intruders)
    speeds = generate("speeds", 30)
    assert any(e.drawn["overtake"] for e in speeds) and not all(e.drawn["overtake"] for e in speeds)
    three = generate("3d", 10)
    assert all(len({round(w[2]) for s in e.swarms for w in s["waypoints"]}) > 1 for e in three)


@pytest.mark.parametrize("family", ["converging", "sizes", "speeds", "3d", "turns"])
def test_swarms_end_as_far_apart_as_they_start(family):
    # the routes go on past the conflict as long as they came to it: the destinations are not
    # shared within detection (where the swarms would loiter in conflict to the end of the run)
    for e in generate(family, 20, seed=3):
        start = [np.asarray(s["center"][:2]) for s in e.swarms]
        end = [np.asarray(s["waypoints"][-1][:2]) for s in e.swarms]
        for i in range(len(e.swarms)):
            for j in range(i):
                d0 = np.linalg.norm(start[i] - start[j])
                d1 = np.linalg.norm(end[i] - end[j])
                assert d1 > min(0.7 * d0, DETECTION), (family, e.index, d0, d1)


def test_every_family_is_a_real_conflict_without_evasion():
    """With mechanism "none" and no filter most encounters collide (8 per family; the planar
    families flown together in one world, the 3-D one in another; the first 110 s, by when
    every conflict point is passed)."""
    planar = [e for f in FAMILIES if f not in ("3d", "alone") for e in generate(f, 8, seed=11)]
    for units in (planar, generate("3d", 8, seed=11)):
        sc, groups, offsets = ge.pack(units, "none", "off", duration=110.0)
        flight = ge.fly(sc, groups, len(units), offsets)
        for family in dict.fromkeys(e.family for e in units):
            hit = [c for e, c in zip(units, flight.collided, strict=True) if e.family == family]
            assert np.mean(hit) > 0.5, (family, hit)


def _hand(swarms, intruders=(), duration=40.0) -> GeneratedEncounter:
    return GeneratedEncounter("hand", 0, list(swarms), list(intruders), True, duration)


def _one(name, center, heading, waypoints, count=1, spread=0.0, speed=20.0):
    return {
        "name": name, "count": count, "spread": spread, "center": center, "heading_deg": heading,
        "waypoints": waypoints, "uav": {"speed": speed},
    }  # fmt: skip


def test_measures_on_hand_built_encounters():
    # 0: two lone UAVs head-on on one line: one colliding pair
    crash = _hand([
        _one("a", [0.0, 0.0, 100.0], 0.0, [[700.0, 0.0, 100.0]]),
        _one("b", [400.0, 0.0, 100.0], 180.0, [[-300.0, 0.0, 100.0]]),
    ])  # fmt: skip
    # 1: a swarm of two flying parallel 3 km apart: both members stranded; its waypoint 5 km
    # ahead cannot be reached in 40 s: the route is not completed
    apart = _hand([_one("c", [0.0, 0.0, 100.0], 0.0, [[5000.0, 0.0, 100.0]], 2, 3000.0)])
    # 2: a lone UAV that completes its route in about 10 s
    easy = _hand([_one("d", [0.0, 0.0, 100.0], 0.0, [[300.0, 0.0, 100.0]])])
    units = [crash, apart, easy]
    sc, groups, offsets = ge.pack(units, "none", "off")
    f = ge.fly(sc, groups, len(units), offsets)
    assert f.collided.tolist() == [True, False, False]
    assert f.pairs.tolist() == [1, 0, 0]
    assert f.min_across[0] < 5.0 and np.isinf(f.min_across[1:]).all()
    assert f.stranded.tolist() == [0, 0, 2, 0]  # per swarm: a, b, c, d
    assert np.isinf(f.done_t[2]) and 8.0 < f.done_t[3] < 12.0
    alone_sc, alone_groups, _ = ge.pack(units, "none", "off", alone=True)
    f.undisturbed_t = ge.fly(alone_sc, alone_groups, alone_groups.size).done_t
    ratio = f.time_ratio()
    assert np.isinf(ratio[2]) and ratio[3] == pytest.approx(1.0, abs=0.01)
    row = ge.rows([f])[0]
    assert row["collided"] == 1 and row["colliding_pairs"] == 1
    assert row["stranded_members"] == 2 and row["encounters_stranding"] == 1
    # swarm c cannot complete alone either: no undisturbed time, so it is not counted
    assert row["swarms"] == 3 and row["completed"] == 1.0
    per = f.encounter_rows()
    assert [r["completed"] for r in per] == [True, False, True]
    assert [r["stranded"] for r in per] == [0, 2, 0]


def test_stranded_counts_members_far_from_their_centroid():
    pos = np.array([[0.0, 0, 0], [10, 0, 0], [2000, 0, 0], [0, 0, 0], [0, 100, 0]])
    swarm = np.array([0, 0, 0, 1, 1])
    # swarm 0's centroid is at x = 670: the member at 2 km and the two near 0 are over 500 m away
    assert stranded(pos, swarm, 2, 500.0).tolist() == [3, 0]
    assert stranded(pos, swarm, 2, 700.0).tolist() == [1, 0]


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [(0, 100, 0.0, 0.036994), (5, 100, 0.021544, 0.111750), (50, 100, 0.403832, 0.596168),
     (10, 10, 0.722467, 1.0), (1, 1000, 0.000177, 0.005643)],
)  # fmt: skip
def test_wilson_interval_known_values(k, n, lo, hi):
    a, b = wilson_interval(k, n)
    assert a == pytest.approx(lo, abs=2e-6) and b == pytest.approx(hi, abs=2e-6)


def test_wilson_interval_of_nothing_is_nan():
    assert all(np.isnan(v) for v in wilson_interval(0, 0))


def test_stranded_is_relative_to_the_undisturbed_spread():
    # a swarm whose formed spread is 600 m (a swarm of 100) has edge members 600 m from its
    # centroid; they are not stranded. One at 1,000 m is (> 500 m and > 1.5 x 600 m)
    def flight(dist, scale):
        dist, swarm = np.asarray(dist, float), np.zeros(len(dist), np.int64)
        f = ge.Flight("hand", "none", "off", *([np.zeros(1)] * 6), np.zeros(1), np.zeros(1))
        f.end_dist, f.end_swarm, f.final_scale = dist, swarm, np.array([scale])
        return f

    alone = flight([100.0, 600.0], 600.0)
    assert ge.stranded_against(flight([100.0, 600.0, 850.0], 850.0), alone).tolist() == [0]
    assert ge.stranded_against(flight([100.0, 600.0, 1000.0], 1000.0), alone).tolist() == [1]
    small = flight([50.0, 80.0], 80.0)  # a tight swarm: the 500 m floor applies
    assert ge.stranded_against(flight([50.0, 450.0, 520.0], 520.0), small).tolist() == [1]


def test_a_small_campaign_per_family_is_safe_with_the_filter(tmp_path, monkeypatch):
    """Issue 11: with the member mechanism and the filter, one encounter of every family (planar
    families in one world, 3-D in another; 21^3 tables to keep the suite fast) has no collision.
    Liveness is asserted in 3-D, where the vertical hold made it (before it, the filter held
    stacked members side by side: 39 % of routes done in time on 8 encounters). In the plane it is
    measured, not asserted: with these coarse tables the `sizes` encounter (20 against 80) does
    not complete, where the default tables do (docs/results.md)."""
    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path))
    planar = [e for f in FAMILIES if f != "3d" for e in generate(f, 1, seed=5)]
    for units in (planar, generate("3d", 1, seed=5)):
        sc, groups, offsets = ge.pack(units, "member", "filter", safety_grid=21)
        flight = ge.fly(sc, groups, len(units), offsets)
        bad = [(e.family, e.index) for e, c in zip(units, flight.collided, strict=True) if c]
        assert not bad, (bad, np.minimum(flight.min_within, flight.min_across).min())
        assert np.minimum(flight.min_within, flight.min_across).min() > 5.0
    # 3-D liveness: every swarm within 1.5x its undisturbed time, none of its members stranded
    sc, groups, _ = ge.pack(units, "none", "off", alone=True, safety_grid=21)
    alone = ge.fly(sc, groups, groups.size)
    flight.undisturbed_t = alone.done_t
    assert (flight.time_ratio() <= ge.COMPLETION_FACTOR).all(), flight.time_ratio()
    assert ge.stranded_against(flight, alone).sum() == 0


def test_the_experiment_runs_the_same_on_the_sweep_engine():
    """Issue 13: each setting is one case of the engine; a local cluster of two workers gives the
    plain loop's table and per-encounter rows exactly."""
    kw = {"mechanisms": ("member",), "safeties": ("off",), "seed": 3}
    serial = ge.run("turns", 2, **kw)
    engine = ge.run("turns", 2, **kw, scheduler=None, workers=2)
    assert ge.rows(serial) == ge.rows(engine)
    assert [r for f in serial for r in f.encounter_rows()] == [
        r for f in engine for r in f.encounter_rows()
    ]


def test_unequal_speeds_stay_live_with_the_right_of_way(tmp_path, monkeypatch):
    """Issue 11: with the filter on every pair, a slow swarm crossing a faster one was held in
    emergencies against it (a slower evader's unavoidable set against a faster pursuer is large)
    and flown along with it: late or never home, members stranded. With the right of way
    (``safety.stands_on``) the faster UAV keeps clear: both swarms home within 1.5x their
    undisturbed time, nobody stranded, still no collision. Two generated encounters (a 127° and
    a 176° crossing), 21^3 tables."""
    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path))
    units = generate("speeds", 2, seed=9)
    sc, groups, _ = ge.pack(units, "none", "off", alone=True, safety_grid=21)
    alone = ge.fly(sc, groups, groups.size)
    out = {}
    for right_of_way in (True, False):
        sc, groups, offsets = ge.pack(units, "member", "filter", safety_grid=21)
        sim = sc.simulation.model_copy(update={"safety_right_of_way": right_of_way})
        flight = ge.fly(sc.model_copy(update={"simulation": sim}), groups, len(units), offsets)
        flight.undisturbed_t = alone.done_t
        assert not flight.collided.any()
        out[right_of_way] = (flight.time_ratio(), ge.stranded_against(flight, alone))
    ratio, strand = out[True]
    assert (ratio <= ge.COMPLETION_FACTOR).all() and strand.sum() == 0, (ratio, strand)
    ratio, strand = out[False]  # without it, the same encounters fail (the test can fail)
    assert (ratio > ge.COMPLETION_FACTOR).any() and strand.sum() > 0, (ratio, strand)


@pytest.mark.parametrize("family", [f for f in FAMILIES if f != "alone"])
def test_swarms_start_apart(family):
    # issue 11: a `turns` draw could start one swarm inside the other (26 of 300 at seed 5,
    # centres 50 m apart): members inside the collision radius at t = 0, counted as collisions
    # and an intruder could start on top of a member (`intruders`, seed 11, encounter 653)
    from swarmguard.encounters import START_GAP, _intruder_gap, _start_gap

    for seed in (5, 21):
        for e in generate(family, 150, seed=seed):
            if len(e.swarms) > 1:
                assert _start_gap(e.swarms) >= START_GAP, (family, seed, e.index)
            assert _intruder_gap(e.swarms, e.intruders) >= START_GAP, (family, seed, e.index)


def _same(x, y) -> bool:
    """Equal bit for bit (arrays: dtype, shape and bytes; containers: item by item)."""
    if isinstance(x, np.ndarray):
        return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
    if isinstance(x, dict):
        return x.keys() == y.keys() and all(_same(x[k], y[k]) for k in x)
    if isinstance(x, list | tuple):
        return len(x) == len(y) and all(_same(a, b) for a, b in zip(x, y, strict=True))
    return x == y or (x != x and y != y)


def test_measures_narrowed_from_the_steps_pictures_are_the_searched_ones(monkeypatch):
    """Issue 15: ``fly`` reads its measures' neighbours from the step's own pictures
    (``neighbors.narrowed``) and hands them to the next step, instead of searching four times a
    step: every field of the flight (the worst trajectories too) and the table are bit for bit
    the ones of each search run on its own (``NARROW`` off, as before). Two encounters each of
    two families, no mechanism (close passes and collisions), the first 50 s."""
    units = generate("intruders", 2, seed=3) + generate("turns", 2, seed=1)
    sc, groups, offsets = ge.pack(units, "none", "off", duration=50.0)
    flights = []
    for narrow in (True, False):
        monkeypatch.setattr(ge, "NARROW", narrow)
        flights.append(ge.fly(sc, groups, len(units), offsets))
    a, b = flights
    differ = [k for k in vars(a) if not _same(vars(a)[k], vars(b)[k])]
    assert not differ, differ
    assert _same(ge.rows([a]), ge.rows([b]))
    # the case measures something: close pairs within CLOSE_RADIUS, collisions, separations
    assert a.collided.any() and np.isfinite(a.min_across).any() and np.isfinite(a.min_within).all()


def test_each_encounter_is_measured_at_its_own_end():
    """A packed world flies as long as its longest encounter; the others' route completion,
    re-forming and end distances (stranded) are taken at their own end: the same as a world cut
    there (the flights are the same up to then)."""
    units = generate("turns", 3, seed=4)
    ends = np.array([30.0, 45.0, 60.0])
    sc, groups, offsets = ge.pack(units, "member", "off", duration=60.0)
    f = ge.fly(sc, groups, len(units), offsets, ends=ends)
    slot = groups[: len(sc.swarms)]
    for m, end in enumerate(ends):
        sc_m, groups_m, offsets_m = ge.pack(units, "member", "off", duration=end)
        cut = ge.fly(sc_m, groups_m, len(units), offsets_m)
        own = slot[f.end_swarm] == m
        np.testing.assert_array_equal(f.end_dist[own], cut.end_dist[own])
        swarms = slot == m
        np.testing.assert_array_equal(f.done_t[swarms], cut.done_t[swarms])
        np.testing.assert_array_equal(f.reformed[swarms], cut.reformed[swarms])
    whole = ge.fly(sc, groups, len(units), offsets)  # no ends: every slot at the world's end
    np.testing.assert_array_equal(
        whole.end_dist[slot[f.end_swarm] == 2], f.end_dist[slot[f.end_swarm] == 2]
    )
    assert not np.array_equal(whole.end_dist, f.end_dist)
    with pytest.raises(ValueError, match="ends"):
        ge.fly(sc, groups, len(units), offsets, ends=ends[:2])
