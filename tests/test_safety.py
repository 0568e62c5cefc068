"""The decision layer: relative states, classification and the least-restrictive filter."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmguard.reach import Air3D, Grid, conflict, victory_domain
from swarmguard.safety import CONFLICT, EMERGENCY, FREE, SafetyTables, filter_rates, relative_states
from swarmguard.safety.filter import _pair_terms


@pytest.fixture(scope="module")
def tables():
    g = Grid.from_bounds([-6, -10, 0], [20, 10, 2 * np.pi], (25, 25, 25), (False, False, True))
    dyn = Air3D()
    return SafetyTables(
        victory_domain(g, dyn, 5.0, 2.8, settings="medium"),
        conflict(g, dyn, 5.0, 2.8, "medium"),
        dyn,
    )


@pytest.fixture(scope="module")
def fast_tables(tmp_path_factory):
    # the UAV (20 m/s) against a faster other (45 m/s): a large unavoidable set, flat inside
    from swarmguard.safety.tables import TableSpec, pair_tables

    spec = TableSpec(va=20.0, ua=0.667, vb=45.0, ub=0.667, radius=5.0, n=31, preset="medium")
    return pair_tables(spec, tmp_path_factory.mktemp("fast-tables"))


def test_relative_states_in_the_uav_frame():
    pos = np.array([[0.0, 0.0, 0.0], [0.0, 10.0, 0.0]])
    psi = np.array([math.pi / 2, math.pi])  # UAV 0 flies north, UAV 1 west
    x = relative_states(pos, psi, np.array([[1], [-1]]))
    np.testing.assert_allclose(x[0, 0], [10.0, 0.0, math.pi / 2], atol=1e-12)  # dead ahead
    assert np.isnan(x[1, 0]).all()


def test_far_pairs_are_free_and_untouched(tables):
    pos = np.array([[0.0, 0.0, 0.0], [500.0, 0.0, 0.0]])
    psi = np.array([0.0, math.pi])
    cmd = np.array([0.3, -0.2])
    rates, cls = filter_rates(tables, pos, psi, np.array([[1], [0]]), cmd, 0.05)
    np.testing.assert_array_equal(rates, cmd)
    assert (cls == FREE).all()


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_pairs_off_the_table_are_free_and_counted(tables, backend):
    from swarmguard.safety import filter_rates_air3d

    fn = filter_rates if backend == "numpy" else filter_rates_air3d
    # UAV 0 has three pairs: one on the table (8 m ahead), one 500 m away (off the table), and
    # one off the table but 50 m above (vertically cleared: free, not counted as off the table)
    pos = np.array([[0.0, 0.0, 0.0], [8.0, 0.0, 0.0], [500.0, 0.0, 0.0], [300.0, 0.0, 50.0]])
    psi = np.array([0.0, math.pi, math.pi, math.pi])
    nbr = np.array([[1, 2, 3], [-1, -1, -1], [0, -1, -1], [-1, -1, -1]])
    tab = dataclasses.replace(tables, vertical_clearance=20.0)
    _, cls, off = fn(tab, pos, psi, nbr, np.zeros(4), 0.05, return_off_table=True)
    np.testing.assert_array_equal(off, [1, 0, 1, 0])
    assert cls[0] == EMERGENCY and cls[2] == FREE
    # the two-value form is unchanged
    assert len(fn(tab, pos, psi, nbr, np.zeros(4), 0.05)) == 2


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_free_needs_both_tables_non_negative(tables, backend):
    # a C table that says "no conflict" everywhere must not free a pair inside the unavoidable
    # set: free is C >= 0 and V >= 0 (docs/model.md §10)
    from swarmguard.safety import filter_rates_air3d

    fn = filter_rates if backend == "numpy" else filter_rates_air3d
    lenient = SafetyTables(tables.victory, np.abs(tables.conflict) + 1.0, tables.dynamics)
    pos = np.array([[0.0, 0.0, 0.0], [8.0, 0.0, 0.0]])
    psi = np.array([0.0, math.pi])
    _, cls = fn(lenient, pos, psi, np.array([[1], [0]]), np.zeros(2), 0.05)
    assert (cls == EMERGENCY).all()


def test_head_on_close_is_an_emergency_with_the_best_control(tables):
    pos = np.array([[0.0, 0.0, 0.0], [8.0, 0.0, 0.0]])
    psi = np.array([0.0, math.pi])
    rates, cls = filter_rates(tables, pos, psi, np.array([[1], [0]]), np.zeros(2), 0.05)
    assert (cls == EMERGENCY).all()
    assert (np.abs(rates) == 1.0).all()  # bang-bang best max-min control


def test_conflict_commands_are_projected_onto_the_safe_interval(tables):
    g = tables.victory.grid
    states = g.states.reshape(-1, 3)
    v = tables.victory.values.reshape(-1)
    c = tables.conflict.reshape(-1)
    band = states[(v > 0.1) & (v < 0.4) & (c < 0)][:200]
    # place UAV 0 at the origin heading east and the other at each relative state
    n = band.shape[0]
    pos = np.zeros((2 * n, 3))
    psi = np.zeros(2 * n)
    pos[n:, 0], pos[n:, 1] = band[:, 0], band[:, 1]
    psi[n:] = band[:, 2]
    nbr = np.full((2 * n, 1), -1)
    nbr[:n, 0] = np.arange(n, 2 * n)
    changed = 0
    for cmd in (1.0, -1.0):
        rates, cls = filter_rates(tables, pos, psi, nbr, np.full(2 * n, cmd), 0.05)
        assert (cls[:n] >= CONFLICT).all()
        assert (np.abs(rates) <= 1.0 + 1e-12).all()
        changed += int((rates[:n] != cmd).sum())
    # near the boundary of the victory domain some turn commands are unsafe and get replaced
    assert n > 50 and changed > 0


def test_campaign_filter_never_collides_and_off_does():
    from swarmguard.experiments.campaign import pair_campaign
    from swarmguard.reach import Air3D, Grid, conflict, victory_domain

    g = Grid.from_bounds([-6, -10, 0], [20, 10, 2 * np.pi], (31, 31, 31), (False, False, True))
    dyn = Air3D()
    # tables for R + 1 m: the filter's margin against the grid's discretisation (dx = 0.87 m)
    dom = victory_domain(g, dyn, 6.0, 1.0, grow_until_converged=True, settings="medium")
    tab = SafetyTables(dom, conflict(g, dyn, 6.0, dom.horizon, "medium"), dyn)
    on = pair_campaign(tab, 1000, seed=1, safety=True, collision_radius=5.0)
    off = pair_campaign(tab, 1000, seed=1, safety=False, collision_radius=5.0)
    assert np.array_equal(on.start, off.start) and (on.start_value >= 0.5).all()
    assert not on.collided.any()
    assert off.collided.sum() > 100


def _pair_scenario(safety: str, angle: float, offset: float):
    from swarmguard.scenario import parse_scenario

    a = math.radians(angle)
    swarm = {"count": 1, "spread": 0.0, "safety": safety}
    first = {**swarm, "name": "a", "center": [-300.0, 0.0, 100.0], "heading_deg": 0.0}
    first["waypoints"] = [[3000.0, 0.0, 100.0]]
    second = {**swarm, "name": "b", "heading_deg": angle}
    second["center"] = [-300.0 * math.cos(a), offset - 300.0 * math.sin(a), 100.0]
    second["waypoints"] = [[3000.0 * math.cos(a), offset + 3000.0 * math.sin(a), 100.0]]
    sim = {"duration": 40.0, "dt": 0.05, "seed": 1, "safety_grid": 41}
    return parse_scenario({"name": "pair", "simulation": sim, "swarms": [first, second]})


@pytest.mark.parametrize(
    ("angle", "offset"), [(180.0, 0.0), (180.0, 3.0), (90.0, 0.0), (135.0, 0.0)]
)
def test_simulator_filter_prevents_pair_collisions(angle, offset, tmp_path_factory, monkeypatch):
    from swarmguard import build, simulate
    from swarmguard.scenario import schedule

    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path_factory.getbasetemp() / "safety-cache"))
    results = {}
    for safety in ("off", "filter"):
        sc = _pair_scenario(safety, angle, offset)
        state, params = build(sc)
        results[safety] = simulate(state, params, *schedule(sc))
    # two UAVs homing straight through each other, no evasion rule: they collide...
    assert results["off"].collisions.sum() > 0
    # ...unless the decision layer filters their turn commands
    on = results["filter"]
    assert on.collisions.sum() == 0 and on.min_across.min() > 5.0
    assert on.safety_counts[:, 1:].sum() > 0  # the layer did act (conflict or emergency)
    # the pairs sensed (within the detection distance) but off the tables are counted, not hidden
    summary = on.summary()
    assert on.off_table.shape == on.safety_counts.shape[:1]
    assert summary["off_table_pair_samples"] == on.off_table.sum() > 0
    assert results["off"].summary()["off_table_pair_samples"] == 0


def _table_nodes(tab):
    """The tables' grid nodes ``[M, 3]`` with V and V0 there."""
    x = tab.victory.grid.states.reshape(-1, 3)
    return x, tab.victory.values.reshape(-1), tab.nominal.values.reshape(-1)


def _pairs_at(states):
    """One pair per relative state ``[m, 3]``: UAV 2q at the origin heading east, UAV 2q + 1 at
    the state; returns ``(pos, psi, nbr)``, each UAV 2q listing its other."""
    n = states.shape[0]
    pos = np.zeros((2 * n, 3))
    pos[1::2, :2] = states[:, :2]
    psi = np.zeros(2 * n)
    psi[1::2] = states[:, 2]
    nbr = np.full((2 * n, 1), -1, np.int64)
    nbr[0::2, 0] = np.arange(1, 2 * n, 2)
    return pos, psi, nbr


def test_emergency_pairs_are_held_on_the_nominal_game(fast_tables):
    # issue 11: inside the worst case's unavoidable set V is flat (no escape direction) and the
    # max-min rate on it is arbitrary; the pair is held on V0 (the other holds its course)
    from swarmguard.safety import filter_rates_air3d

    tab = fast_tables
    x, v, v0 = _table_nodes(tab)
    near = (v0 > 0.0) & (v0 < 3.0)  # lost in the worst case, and near the nominal boundary
    pick = np.flatnonzero((v < -5.0) & near & (np.hypot(x[:, 0], x[:, 1]) > 40.0))
    assert pick.size > 60  # states lost in the worst case but not against a straight other
    rng = np.random.default_rng(4)
    pos, psi, nbr = _pairs_at(x[rng.choice(pick, 40, replace=False)])
    n = pos.shape[0] // 2
    cmd = rng.uniform(-0.6, 0.6, 2 * n)
    _, _, (_, _, na, nb) = _pair_terms(tab.as_set, pos, psi, nbr, np.zeros(2 * n, np.int64), 0.05)
    na, nb = na[0::2], nb[0::2]  # each UAV's one pair: its V0 line after one step
    for fn in (filter_rates, filter_rates_air3d):
        rates, cls = fn(tab, pos, psi, nbr, cmd, 0.05)
        assert (cls[0::2] == EMERGENCY).all()
        # held on V0 >= 0 (to first order) wherever a rate can hold it; elsewhere the best
        # nominal escape, u_max sign(b0)
        can = na + np.abs(nb) * 0.667 >= 0.0
        assert can.sum() > 20 and (~can).sum() > 0
        assert (na + nb * rates[0::2] >= -1e-9)[can].all()
        np.testing.assert_allclose(rates[0::2][~can], 0.667 * np.sign(nb[~can]))
    # read on the flat V alone, the same pairs are not: some rates let V0 fall below 0
    bare = dataclasses.replace(tab, nominal=None)
    r_bare, _ = filter_rates_air3d(bare, pos, psi, nbr, cmd, 0.05)
    assert (na + nb * r_bare[0::2] < 0)[can].sum() >= 3


def test_a_lost_worst_case_against_a_faster_other_is_not_chased(fast_tables):
    # issue 11, traced in `intruders`: deep in a faster other's unavoidable set, with a wide
    # nominal margin (every rate V0-safe), the rate that slowed V's fall spent that margin;
    # where no rate raises V, the UAV flies the nominal game's escape u_max sign(b0)
    from swarmguard.safety import filter_rates_air3d
    from swarmguard.safety.filter import FLAT

    tab = fast_tables
    x, v, v0 = _table_nodes(tab)
    pick = np.flatnonzero((v < -10.0) & (v0 > 15.0) & (np.hypot(x[:, 0], x[:, 1]) > 60.0))
    rng = np.random.default_rng(11)
    pos, psi, nbr = _pairs_at(x[rng.choice(pick, min(60, pick.size), replace=False)])
    n = pos.shape[0] // 2
    cmd = rng.uniform(-0.6, 0.6, 2 * n)
    _, val, (la, lb, na, nb) = _pair_terms(
        tab.as_set, pos, psi, nbr, np.zeros(2 * n, np.int64), 0.05
    )
    val, la, lb, na, nb = (a[0::2] for a in (val, la, lb, na, nb))
    umax = 0.667
    rise = np.maximum(la - umax * lb, la + umax * lb) - val  # the best rate's gain in V
    lost = rise < FLAT
    assert lost.sum() > 10 and (na - umax * np.abs(nb) >= 0).all()  # every rate V0-safe
    for fn in (filter_rates, filter_rates_air3d):
        rates, cls = fn(tab, pos, psi, nbr, cmd, 0.05)
        assert (cls[0::2] == EMERGENCY).all()
        np.testing.assert_allclose(rates[0::2][lost], umax * np.sign(nb[lost]))


def _arc(pos, psi, u, v, dt):
    """Each UAV on its exact arc for ``dt`` at turn rate ``u`` [rad/s] and speed ``v`` [m/s]:
    ``pos`` ``[N, 3]`` moved in place; returns the new headings."""
    turn = np.abs(u) > 1e-12
    w = np.where(turn, u, 1.0)
    pos[:, 0] += np.where(turn, v / w * (np.sin(psi + u * dt) - np.sin(psi)),
                          v * np.cos(psi) * dt)  # fmt: skip
    pos[:, 1] += np.where(turn, -v / w * (np.cos(psi + u * dt) - np.cos(psi)),
                          v * np.sin(psi) * dt)  # fmt: skip
    return psi + u * dt


def _fly_between_two(tab, backend, offset):
    # issue 11, traced in `intruders`: a 20 m/s UAV and two 45 m/s intruders crossing its track
    # from both sides, each timed to be where the UAV will be in 3 s; the UAV's rules fly it
    # straight, the filter acts; exact arcs, the intruders hold their courses
    from swarmguard.safety.filter import filter_commands, filter_commands_reference

    fn = filter_commands if backend == "compiled" else filter_commands_reference
    dt, v = 0.05, np.array([20.0, 45.0, 45.0])
    pos = np.array([[0.0, 0, 0], [60.0 + offset, -135.0, 0], [60.0 - offset, 135.0, 0]])
    psi = np.array([0.0, math.pi / 2, -math.pi / 2])
    nbr, none = np.array([[1, 2], [-1, -1], [-1, -1]]), np.full((3, 0), -1, np.int64)
    on = np.array([True, False, False])
    closest, rates, both = math.inf, [], 0
    for _ in range(160):
        r, _, _ = fn(tab, pos, psi, nbr, none, on, np.ones(3), np.zeros(3), np.full(3, 0.667),
                       dt, speed=v)  # fmt: skip
        u = np.array([r[0], 0.0, 0.0])
        pairs, _, _ = _pair_terms(tab.as_set, pos, psi, nbr, np.zeros(3, np.int64), dt)
        both += int((pairs[:2] == EMERGENCY).all())
        rates.append(u[0])
        psi = _arc(pos, psi, u, v, dt)
        closest = min(closest, float(np.hypot(*(pos[1:, :2] - pos[0, :2]).T).min()))
    return closest, np.array(rates), both


@pytest.mark.parametrize("offset", [0.0, 10.0])
def test_the_escape_clears_two_intruders_closing_from_both_sides(fast_tables, offset, monkeypatch):
    from swarmguard.safety import filter as filt

    radius = 5.0  # the tables' collision radius R
    far, rates, both = _fly_between_two(fast_tables, "compiled", offset)
    ref_far, ref_rates, _ = _fly_between_two(fast_tables, "numpy", offset)
    assert both > 20  # two emergency pairs at once for a second or more: the escape's case
    np.testing.assert_allclose(rates, ref_rates, atol=1e-9)
    assert far > radius and abs(far - ref_far) < 1e-6
    if offset:
        return
    # the one-step max-min of the held lines alone (the fallback) holds the UAV between them
    monkeypatch.setattr(filt, "_escape", lambda geo, m, va, umax, horizon, fallback: fallback)
    near, _, _ = _fly_between_two(fast_tables, "numpy", offset)
    assert near < radius


def test_the_escape_reads_the_given_speeds(fast_tables):
    # the multi-threat escape predicts with the UAVs' own speeds where they are given; the
    # compiled filter and its oracle agree with and without them
    from swarmguard.neighbors import ANY, knn
    from swarmguard.safety.filter import filter_commands, filter_commands_reference

    rng = np.random.default_rng(8)
    n = 300
    pos = np.c_[rng.uniform(0, 600, (n, 2)), np.zeros(n)]
    psi = rng.uniform(-np.pi, np.pi, n)
    nbr = knn(pos, 0, 120.0, 5, ANY).idx
    args = (fast_tables, pos, psi, nbr, np.full((n, 0), -1, np.int64), np.ones(n, np.bool_),
            np.ones(n), rng.uniform(-1, 1, n), np.full(n, 0.667), 0.05)  # fmt: skip
    speed = rng.uniform(15.0, 50.0, n)
    out = {}
    for sp in (None, speed):
        r1, c1, _ = filter_commands(*args, speed=sp)
        r2, c2, _ = filter_commands_reference(*args, speed=sp)
        np.testing.assert_array_equal(c1, c2)
        np.testing.assert_allclose(r1, r2, atol=1e-9)
        out[sp is None] = r1
    assert (out[True] != out[False]).sum() > 0  # the speeds change some escapes


@pytest.mark.parametrize("nominal", [False, True])
@pytest.mark.parametrize("dt", [0.0, 0.05])
def test_compiled_filter_matches_the_numpy_filter_with_a_faster_other(fast_tables, dt, nominal):
    from swarmguard.neighbors import ANY, knn
    from swarmguard.safety import filter_rates_air3d

    tab = fast_tables if nominal else dataclasses.replace(fast_tables, nominal=None)
    rng = np.random.default_rng(5)
    n = 300
    pos = np.c_[rng.uniform(0, 600, (n, 2)), np.zeros(n)]
    psi = rng.uniform(-np.pi, np.pi, n)
    nbr = knn(pos, 0, 120.0, 5, ANY).idx
    cmd = rng.uniform(-1, 1, n)
    r1, c1 = filter_rates(tab, pos, psi, nbr, cmd, dt)
    r2, c2 = filter_rates_air3d(tab, pos, psi, nbr, cmd, dt)
    np.testing.assert_array_equal(c1, c2)
    np.testing.assert_allclose(r1, r2, atol=1e-9)
    assert (c1 == EMERGENCY).sum() > 50 and (c1 == CONFLICT).sum() > 5


def test_compiled_filter_matches_the_numpy_filter_on_speed_bands(tmp_path_factory):
    # the compiled filter's band terms against the generic NumPy lines of Air3DBands
    from swarmguard.neighbors import ANY, knn
    from swarmguard.safety import filter_rates_air3d
    from swarmguard.safety.tables import TableSpec, classed, pair_tables

    spec = classed(TableSpec(va=18.0, ua=0.6, vb=27.0, ub=0.7, radius=5.0, n=25), 0.2)
    assert spec.va_band > 1.0 and spec.vb_band > 1.0
    tab = pair_tables(spec, tmp_path_factory.mktemp("band-tables"))
    rng = np.random.default_rng(6)
    n = 300
    pos = np.c_[rng.uniform(0, 1500, (n, 2)), np.zeros(n)]
    psi = rng.uniform(-np.pi, np.pi, n)
    nbr = knn(pos, 0, 150.0, 5, ANY).idx
    cmd = rng.uniform(-1, 1, n)
    r1, c1 = filter_rates(tab, pos, psi, nbr, cmd, 0.05)
    r2, c2 = filter_rates_air3d(tab, pos, psi, nbr, cmd, 0.05)
    np.testing.assert_array_equal(c1, c2)
    np.testing.assert_allclose(r1, r2, atol=1e-9)
    assert (c1 == EMERGENCY).sum() > 20 and (c1 == CONFLICT).sum() > 5


@pytest.mark.parametrize("dt", [0.0, 0.05])
def test_compiled_filter_matches_the_numpy_filter(tables, dt):
    from swarmguard.neighbors import ANY, knn
    from swarmguard.safety import filter_rates_air3d

    rng = np.random.default_rng(3)
    n = 300
    pos = np.c_[rng.uniform(0, 150, (n, 2)), np.zeros(n)]
    psi = rng.uniform(-np.pi, np.pi, n)
    nbr = knn(pos, 0, 30.0, 6, ANY).idx
    cmd = rng.uniform(-1, 1, n)
    r1, c1 = filter_rates(tables, pos, psi, nbr, cmd, dt)
    r2, c2 = filter_rates_air3d(tables, pos, psi, nbr, cmd, dt)
    np.testing.assert_array_equal(c1, c2)
    np.testing.assert_allclose(r1, r2, atol=1e-12)
    assert (c1 > FREE).sum() > 50
    # in 3-D, with a vertical clearance: both filters drop the same vertically separated pairs
    pos[:, 2] = rng.uniform(0, 30, n)
    tab3 = dataclasses.replace(tables, vertical_clearance=12.0)
    r3, c3 = filter_rates(tab3, pos, psi, nbr, cmd, dt)
    r4, c4 = filter_rates_air3d(tab3, pos, psi, nbr, cmd, dt)
    np.testing.assert_array_equal(c3, c4)
    np.testing.assert_allclose(r3, r4, atol=1e-12)
    assert 0 < (c3 > FREE).sum() < (c1 > FREE).sum()


def test_simulator_entry_point_matches_its_oracle(tables):
    from swarmguard.neighbors import OTHER, SAME, knn
    from swarmguard.safety import filter_commands, filter_commands_reference

    rng = np.random.default_rng(8)
    n = 240
    pos = np.c_[rng.uniform(0, 120, (n, 2)), rng.uniform(0, 20, n)]
    psi = rng.uniform(-np.pi, np.pi, n)
    swarm = (np.arange(n) % 3).astype(np.int64)
    mates = knn(pos, swarm, 30.0, 4, SAME).idx
    threats = knn(pos, swarm, 30.0, 3, OTHER).idx
    on = swarm != 2  # swarm 2 does not filter
    gain, dpsi, rmax = rng.uniform(0.5, 2, n), rng.uniform(-2, 2, n), np.full(n, 0.8)
    tab = dataclasses.replace(tables, vertical_clearance=15.0)
    args = (tab, pos, psi, mates, threats, on, gain, dpsi, rmax, 0.05)
    r1, c1, o1 = filter_commands_reference(*args)
    r2, c2, o2 = filter_commands(*args)
    np.testing.assert_array_equal(c1, c2)
    np.testing.assert_array_equal(o1, o2)  # pairs off the table, counted alike
    assert o2[on].sum() > 0 and (o2[~on] == 0).all()
    np.testing.assert_allclose(r1, r2, atol=1e-12)  # NaN where not filtered, in both
    assert np.isnan(r2[~on]).all() and np.isfinite(r2[on]).all() and (c2[on] > FREE).sum() > 20
    # a free UAV keeps its saturated command
    free = on & (c2 == FREE)
    np.testing.assert_allclose(r2[free], np.clip(gain * dpsi, -0.8, 0.8)[free])


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_vertically_separated_pairs_are_free(tables, backend):
    from swarmguard.safety import filter_rates_air3d, vertical_clearance

    fn = filter_rates if backend == "numpy" else filter_rates_air3d
    clear = vertical_clearance(5.0, 1.0, 1.5, 2.0)
    assert clear == pytest.approx(10.0)
    tab = dataclasses.replace(tables, vertical_clearance=clear)
    psi = np.array([0.0, math.pi])
    cmd = np.array([0.3, -0.2])
    nbr = np.array([[1], [0]])
    for dz, want in (
        (clear, FREE),
        (clear + 50.0, FREE),
        (clear - 0.1, EMERGENCY),
        (0.0, EMERGENCY),
    ):
        # head-on at 8 m horizontally: an emergency in the plane
        pos = np.array([[0.0, 0.0, 100.0], [8.0, 0.0, 100.0 + dz]])
        rates, cls = fn(tab, pos, psi, nbr, cmd, 0.05)
        assert (cls == want).all(), dz
        if want == FREE:
            np.testing.assert_array_equal(rates, cmd)
    with pytest.raises(ValueError, match="climb rates >= 0"):
        vertical_clearance(5.0, -1.0, 1.0, 2.0)


def _filter_run(raw, tmp_path_factory, monkeypatch):
    from swarmguard import build, simulate
    from swarmguard.scenario import parse_scenario, schedule

    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path_factory.getbasetemp() / "safety-cache"))
    sc = parse_scenario(raw, "test")
    state, params = build(sc)
    return simulate(state, params, *schedule(sc)), params


def _swarm(name, x, speed, count=8, **extra):
    return {
        "name": name, "count": count, "center": [x, 0.0, 100.0], "spread": 250.0,
        "heading_deg": 0.0, "heading_spread_deg": 5.0, "waypoints": [[6000.0, 0.0, 100.0]],
        "capture_radius": 150.0, "lookahead": 400.0, "safety": "filter", "uav": {"speed": speed},
        **extra,
    }  # fmt: skip


def test_overtaking_with_the_filter_does_not_collide(tmp_path_factory, monkeypatch):
    # issue 11: a swarm at 28 m/s overtakes one at 15 m/s on the same track, no evasion rule. The
    # one table (28 m/s against 28 m/s) matched neither swarm: 34 collision samples, 0.31 m.
    sim = {"duration": 250.0, "dt": 0.05, "seed": 3, "record_interval": 5.0, "safety_grid": 21}
    raw = {"name": "overtake", "simulation": sim,
           "swarms": [_swarm("fast", -1500.0, 28.0), _swarm("slow", 0.0, 15.0)]}  # fmt: skip
    run, params = _filter_run(raw, tmp_path_factory, monkeypatch)
    assert len(params.safety_tables.tables) == 4
    assert run.collisions.sum() == 0 and run.min_across.min() > 5.0


def test_a_far_faster_intruder_does_not_make_mates_emergencies(tmp_path_factory, monkeypatch):
    # issue 11: a 40 m/s intruder 10 km away, never sensed, set the one table for every pair: a
    # quarter of the members were emergencies against their mates, pairs down to 0.49 m
    sim = {"duration": 120.0, "dt": 0.05, "seed": 3, "record_interval": 5.0, "safety_grid": 21}
    raw = {"name": "far", "simulation": sim,
           "swarms": [_swarm("s", 0.0, 20.0, count=20, spread=300.0, mechanism="member")],
           "intruders": [{"name": "fast", "start": [0.0, 10000.0, 100.0], "heading_deg": 90.0,
                          "speed": 40.0}]}  # fmt: skip
    run, _ = _filter_run(raw, tmp_path_factory, monkeypatch)
    assert run.safety_counts[:, EMERGENCY].sum() == 0
    assert run.collisions.sum() == 0 and np.nanmin(run.min_within) > 30.0


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_multi_table_filter_reads_each_pair_on_its_airframes(tables, backend):
    # a TableSet of two airframes: pair (i, j) is read on table pair[a_i, a_j]; the kernel equals
    # its NumPy twin, and each UAV's result equals a one-table filter of its pairs on that table
    from swarmguard.safety import TableSet, filter_commands, filter_commands_reference

    lenient = SafetyTables(tables.victory, np.abs(tables.conflict) + 1.0, tables.dynamics)
    tset = TableSet((tables, lenient), np.array([[0, 1], [1, 1]]))
    rng = np.random.default_rng(4)
    n = 200
    pos = np.c_[rng.uniform(0, 60, (n, 2)), np.zeros(n)]
    psi = rng.uniform(-np.pi, np.pi, n)
    from swarmguard.neighbors import ANY, knn

    nbr = knn(pos, 0, 20.0, 5, ANY).idx
    airframe = (np.arange(n) % 2).astype(np.int64)
    args = (pos, psi, nbr, np.full((n, 0), -1, np.int64), np.ones(n, bool), np.ones(n),
            rng.uniform(-1, 1, n), np.full(n, np.inf), 0.05)  # fmt: skip
    fn = filter_commands if backend == "compiled" else filter_commands_reference
    r1, c1, _ = fn(tset, *args, airframe)
    r2, c2, _ = filter_commands_reference(tset, *args, airframe)
    np.testing.assert_array_equal(c1, c2)
    np.testing.assert_allclose(r1, r2, atol=1e-12)
    # UAVs of airframe 0 against airframe-0 neighbours only: as the one-table filter
    only0 = np.where((airframe[np.maximum(nbr, 0)] == 0) & (nbr >= 0), nbr, -1)
    args0 = (pos, psi, only0, *args[3:])
    r3, c3, _ = filter_commands(tset, *args0, airframe)
    r4, c4, _ = filter_commands(tables, *args0)
    a0 = airframe == 0
    np.testing.assert_array_equal(c3[a0], c4[a0])
    np.testing.assert_allclose(r3[a0], r4[a0], atol=1e-12)
    assert (c1 > FREE).sum() > 20


def test_maximin_rate_weighs_every_pair():
    from swarmguard.safety import maximin_rate

    # one pair: its best max-min control; a tie (b = 0) turns right
    assert maximin_rate(np.array([-1.0]), np.array([0.5]), 1.0) == 1.0
    assert maximin_rate(np.array([-1.0]), np.array([0.0]), 1.0) == -1.0
    # two pairs pulling opposite ways: the crossing of their lines, not one pair's bang-bang
    u = maximin_rate(np.array([-1.0, -1.0]), np.array([1.0, -3.0]), 1.0)
    assert u == pytest.approx(0.0)  # the lines -1 + u and -1 - 3u cross at u = 0


def test_vertical_hold_matches_its_oracle_and_holds_some_pairs(tables):
    # 3-D pictures: altitude gaps up to 60 m (clearance 80 m); climbs of unequal airframes
    from swarmguard.neighbors import OTHER, SAME, knn
    from swarmguard.safety import filter_commands, filter_commands_reference

    rng = np.random.default_rng(21)
    n = 300
    pos = np.c_[rng.uniform(0, 120, (n, 2)), rng.uniform(0, 60, n)]
    psi = rng.uniform(-np.pi, np.pi, n)
    swarm = (np.arange(n) % 3).astype(np.int64)
    mates, threats = knn(pos, swarm, 40.0, 4, SAME).idx, knn(pos, swarm, 40.0, 3, OTHER).idx
    on = np.ones(n, bool)
    gain, dpsi, rmax = rng.uniform(0.5, 2, n), rng.uniform(-2, 2, n), np.full(n, 0.8)
    gmax = np.where(swarm == 1, 0.35, 0.52)
    vertical = (rng.uniform(-0.5, 0.5, n) * gmax, gmax, np.full(n, 0.4),
                rng.uniform(15.0, 25.0, n), np.full(n, 5.0))  # fmt: skip
    tab = dataclasses.replace(tables, vertical_clearance=80.0)
    args = (tab, pos, psi, mates, threats, on, gain, dpsi, rmax, 0.05)
    r1, c1, _, g1 = filter_commands_reference(*args, vertical=vertical)
    r2, c2, _, g2 = filter_commands(*args, vertical=vertical)
    np.testing.assert_array_equal(c1, c2)
    np.testing.assert_allclose(r1, r2, atol=1e-12)
    np.testing.assert_array_equal(g1, g2)  # NaN (not held) alike, and ±rate alike
    held = np.isfinite(g2)
    assert 10 < held.sum() < (c2 > FREE).sum()  # both paths taken
    np.testing.assert_array_equal(np.abs(g2[held]), 0.4)
    # a held UAV whose every acting pair is held keeps its rule command: fewer rates changed
    plain, _, _ = filter_commands(*args)
    command = np.clip(gain * dpsi, -rmax, rmax)
    assert (np.abs(r2 - command) > 1e-12).sum() < (np.abs(plain - command) > 1e-12).sum()


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    dz=st.floats(-80.0, 80.0), gamma=st.floats(-0.5, 0.5), grm=st.floats(0.1, 1.0),
    speed=st.floats(10.0, 40.0), other=st.floats(5.0, 40.0), gmax_b=st.floats(0.0, 0.5),
)  # fmt: skip
def test_a_held_pair_never_closes_within_the_collision_radius(dz, gamma, grm, speed, other, gmax_b):
    """Soundness of hold_direction: the UAV turns its path angle away at its full rate (as the
    simulator's advance does, with the hard stop at the bound); the other climbs toward it at
    its full climb rate from the start. When the pair is held, the gap never drops below R."""
    from swarmguard.safety import hold_direction

    gmax_a, dt, radius = 0.5, 0.05, 5.0
    climb_a, climb_b = speed * math.sin(gmax_a), other * math.sin(gmax_b)
    s = int(hold_direction(dz, gamma, gmax_a, grm, speed, climb_a, climb_b, radius, dt))
    if s == 0:
        return
    assert s == (-1 if dz > 0 else 1)
    gap, g = abs(dz), gamma
    for _ in range(2000):
        rg = s * grm
        if g + rg * dt > gmax_a:
            rg = (gmax_a - g) / dt
        elif g + rg * dt < -gmax_a:
            rg = (-gmax_a - g) / dt
        gm = g + 0.5 * rg * dt  # the advance kernel's midpoint
        own_toward = speed * math.sin(gm) * (-s)  # positive: own moves toward the other
        gap -= (own_toward + climb_b) * dt
        g += rg * dt
        assert gap >= radius - 1e-9


def _two_speed_set(tables):
    # airframe 0 slow, 1 fast: table (a, b) has the evader speed of a, the pursuer speed of b
    from swarmguard.safety import TableSet

    def tab(va, vb, shift):
        dyn = dataclasses.replace(tables.dynamics, va=va, vb=vb)
        vic = dataclasses.replace(tables.victory, values=tables.victory.values + shift)
        return SafetyTables(vic, tables.conflict + shift, dyn)

    return TableSet((tab(4.0, 4.0, 0.0), tab(4.0, 7.0, -1.0), tab(7.0, 4.0, 1.0),
                     tab(7.0, 7.0, 0.0)), np.array([[0, 1], [2, 3]]))  # fmt: skip


def _random_pairs(n, seed):
    from swarmguard.neighbors import OTHER, SAME, knn

    rng = np.random.default_rng(seed)
    pos = np.c_[rng.uniform(0, 200, (n, 2)), np.zeros(n)]  # sparse: a UAV has few pairs
    psi = rng.uniform(-np.pi, np.pi, n)
    swarm = (np.arange(n) % 2).astype(np.int64)
    mates, threats = knn(pos, swarm, 6.0, 2, SAME).idx, knn(pos, swarm, 25.0, 4, OTHER).idx
    return rng, pos, psi, swarm, mates, threats


def test_right_of_way_kernel_matches_its_oracle(tables):
    # issue 11: the slower UAV of a cooperative pair stands on where the faster keeps clear; the
    # compiled filter equals the NumPy one with it on, and it frees pairs only of the slower
    from swarmguard.safety import filter_commands, filter_commands_reference, stands_on

    tset = _two_speed_set(tables)
    n = 300
    rng, pos, psi, swarm, mates, threats = _random_pairs(n, 12)
    airframe = swarm.copy()  # swarm 0 slow, swarm 1 fast
    on = np.ones(n, bool)
    on[rng.choice(n, 30, replace=False)] = False
    prev = rng.choice([FREE, CONFLICT, EMERGENCY], n, p=[0.5, 0.3, 0.2]).astype(np.int8)
    args = (tset, pos, psi, mates, threats, on, np.ones(n), rng.uniform(-1, 1, n),
            np.full(n, 0.8), 0.05, airframe)  # fmt: skip
    r1, c1, o1 = filter_commands_reference(*args, prev=prev)
    r2, c2, o2 = filter_commands(*args, prev=prev)
    np.testing.assert_array_equal(c1, c2)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_allclose(r1, r2, atol=1e-12)
    r0, c0, _ = filter_commands(*args)  # every pair acts
    changed = ~np.isclose(r0, r2, atol=1e-12, equal_nan=True)
    assert changed.sum() > 5 and (airframe[changed] == 0).all()  # only slow UAVs are freed
    assert (c2 <= c0).all() and (c2 < c0).any()
    nbr = np.where(on[:, None], np.concatenate([mates, threats], 1), -1)
    yields = stands_on(tset, pos, psi, nbr, on, airframe, prev)
    j = np.maximum(nbr, 0)
    assert yields.any()
    assert not yields[airframe == 1].any()  # the faster never leaves a pair to the slower
    assert not (yields & (prev[j] == EMERGENCY)).any()  # nor to one in an emergency
    assert not (yields & ~on[j]).any() and not (yields & (nbr < 0)).any()
    # each freed pair is one the faster UAV filters itself
    for i, q in zip(*np.nonzero(yields), strict=True):
        assert i in nbr[nbr[i, q]]


def test_right_of_way_leaves_the_pair_to_the_faster_uav(tables):
    from swarmguard.safety import stands_on

    tset = _two_speed_set(tables)
    # i (slow, at the origin heading +x) and j (fast) 8 m ahead, crossing: a conflict for i
    pos = np.array([[0.0, 0.0, 0.0], [8.0, 2.0, 0.0]])
    psi = np.array([0.0, 2.0])
    nbr = np.array([[1], [0]])
    on = np.ones(2, bool)
    base = stands_on(tset, pos, psi, nbr, on, np.array([0, 1]), np.zeros(2, np.int8))
    x_ji = relative_states(pos, psi, nbr)[1, 0]
    v_j = float(interpolate_value(tset.tables[2], x_ji))
    assert base.tolist() == [[v_j >= 0.0], [False]]
    # the same pair in one speed class: symmetric, both act
    same = stands_on(tset, pos, psi, nbr, on, np.array([1, 1]), np.zeros(2, np.int8))
    assert not same.any()
    # j in an emergency at the last step, or not filtered: i acts
    assert not stands_on(tset, pos, psi, nbr, on, np.array([0, 1]), np.array([0, 2])).any()
    assert not stands_on(tset, pos, psi, nbr, np.array([True, False]), np.array([0, 1]),
                         np.zeros(2, np.int8)).any()  # fmt: skip
    # i is not among j's pairs: i acts
    assert not stands_on(tset, pos, psi, np.array([[1], [-1]]), on, np.array([0, 1]),
                         np.zeros(2, np.int8)).any()  # fmt: skip


def interpolate_value(tab, x):
    from swarmguard.reach.interpolate import interpolate

    return interpolate(tab.victory.grid, tab.victory.values, x[None], outside="raise")[0]


@pytest.fixture(scope="module")
def mate_and_fast(tmp_path_factory, fast_tables):
    # a TableSet of two airframes: 20 m/s UAVs (airframe 0) among themselves, and against a
    # 45 m/s intruder (airframe 1, never filtered)
    from swarmguard.safety import TableSet
    from swarmguard.safety.tables import TableSpec, pair_tables

    spec = TableSpec(va=20.0, ua=0.667, vb=20.0, ub=0.667, radius=5.0, n=31, preset="medium")
    mate = pair_tables(spec, tmp_path_factory.mktemp("mate-tables"))
    return TableSet((mate, fast_tables), np.array([[0, 1], [0, 1]]))


def _three_bodies(tset, backend, draws, seed=1, only=None):
    # two filtered 20 m/s mates and one 45 m/s intruder holding its course, drawn at random: the
    # intruder and the mate each timed (2-4.5 s) to cross UAV 0's straight track from any
    # bearing; every rule command 0 (straight on), the filter acts; exact arcs. Returns per
    # encounter UAV 0's closest approach to its mate and to the intruder [m] (``only``: of the
    # encounters drawn, fly these alone)
    from swarmguard.safety.filter import filter_commands, filter_commands_reference

    fn = filter_commands if backend == "compiled" else filter_commands_reference
    rng = np.random.default_rng(seed)
    dt, v, af = 0.05, np.array([20.0, 20.0, 45.0]), np.array([0, 0, 1])
    nbr, none = np.array([[1, 2], [0, 2], [-1, -1]]), np.full((3, 0), -1, np.int64)
    on, out, k = np.array([True, True, False]), [], -1
    for _ in range(draws):
        (tm, ti), (bm, bi) = rng.uniform(2.0, 4.5, 2), rng.uniform(-np.pi, np.pi, 2)
        pos = np.zeros((3, 3))
        pos[1, :2] = [20 * tm - 20 * tm * math.cos(bm), -20 * tm * math.sin(bm)]
        pos[2, :2] = [20 * ti - 45 * ti * math.cos(bi), -45 * ti * math.sin(bi)]
        pos[1:, :2] += rng.normal(0.0, 5.0, (2, 2))
        if (
            min(np.hypot(*(pos[1:, :2] - pos[0, :2]).T)) < 30
            or np.hypot(*(pos[1, :2] - pos[2, :2])) < 30
        ):
            continue  # the draw starts too close to be an encounter
        k += 1
        if only is not None and k not in only:
            continue
        psi, closest = np.array([0.0, bm, bi]), [math.inf, math.inf]
        for _ in range(200):
            r, _, _ = fn(tset, pos, psi, nbr, none, on, np.ones(3), np.zeros(3),
                         np.full(3, 0.667), dt, af, speed=v)  # fmt: skip
            u = np.where(on, r, 0.0)
            psi = _arc(pos, psi, u, v, dt)
            d = np.hypot(*(pos[1:, :2] - pos[0, :2]).T)
            closest = [min(closest[0], float(d[0])), min(closest[1], float(d[1]))]
        out.append(closest)
    return np.array(out)


def test_one_emergency_against_a_faster_other_looks_ahead_past_its_mates(
    mate_and_fast, monkeypatch
):
    # issue 11, traced in `intruders` (seed 11, encounter 685): two mates, each an emergency
    # against one faster intruder; the one-pair max-min u0* = u_max sign(b0) is blind to the
    # mate, flipped sign every step, and the mates closed head-on. The escape now looks ahead
    # over every acting pair there too
    from swarmguard.safety import filter as filt

    radius = 5.0
    # 80 draws: 68 encounters; measured on 501 of this draw, the new rule lost 1 mate pair (0.21 m,
    # encounter 163), the old one 6 of the first 209 (docs/results.md)
    new = _three_bodies(mate_and_fast, "compiled", 80)
    assert len(new) > 60
    assert new.min() > radius  # neither the mate nor the intruder within R
    ref = _three_bodies(mate_and_fast, "numpy", 80, only=range(6))
    np.testing.assert_allclose(new[:6], ref, atol=1e-6)
    # the rule before (the escape only with two emergency pairs) on two encounters it lost
    lost = [74, 77]
    real = filt._escape

    def two_emergencies_only(geo, m, va, umax, horizon, fallback):
        if (geo[:m, 5] < 0).sum() >= 2:
            return real(geo, m, va, umax, horizon, fallback)
        return fallback

    draws = 100
    kept = _three_bodies(mate_and_fast, "compiled", draws, only=lost)
    monkeypatch.setattr(filt, "_escape", two_emergencies_only)
    old = _three_bodies(mate_and_fast, "numpy", draws, only=lost)
    assert len(old) == len(kept) == 2
    assert (old[:, 0] < radius).all() and (kept.min() > radius)
