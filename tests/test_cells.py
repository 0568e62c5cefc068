"""The rules in the k-NN search's cell order (``rules.cells``, issue 15): the search's cell-order
pictures, the reorder kernels' parallel builds against NumPy, the rules and blend in cell order
against the fused call bit for bit, and whole steps with and without the cell order (and against
the reference step)."""

from __future__ import annotations

import importlib
import math
from types import SimpleNamespace

import numpy as np
import pytest

import swarmguard
from swarmguard import neighbors, threads
from swarmguard.arrays import records
from swarmguard.neighbors import OTHER, SAME, knn, mates_and_threats, search_in_cells
from swarmguard.rules import cells, evasion, following
from swarmguard.rules.fused import rules_and_blend
from swarmguard.scenario import parse_scenario

#: above every new kernel's parallel threshold (the cheapest, ``_from_cells``, costs 1 per UAV)
N = 30_000
K = 12
#: the module (``swarmguard.simulate`` is also the package's function of that name)
sim = importlib.import_module("swarmguard.simulate")


def _world(seed: int = 4):
    """N UAVs of two swarms mixed over a box at step.py's density (a 60 m lattice), in random
    index order, with every per-UAV input of the rules set to something that makes them act."""
    rng = np.random.default_rng(seed)
    side = 60.0 * math.ceil(math.sqrt(N))
    pos = np.column_stack(
        [rng.uniform(0, side, N), rng.uniform(0, side, N), rng.uniform(90, 110, N)]
    )
    swarm = rng.integers(0, 2, N).astype(np.int64)
    psi, gamma = rng.uniform(-np.pi, np.pi, N), rng.uniform(-0.1, 0.1, N)
    speed = rng.uniform(15.0, 25.0, N)
    partner = rng.integers(-1, N, N).astype(np.int64)
    target = pos + rng.normal(0.0, 500.0, (N, 3))
    target[rng.random(N) < 0.1] = np.nan  # no goal
    f = {
        "pos": pos, "swarm": swarm, "psi": psi, "gamma": gamma, "speed": speed,
        "partner": partner, "target": target, "min_interval": rng.uniform(40.0, 90.0, N),
        "collision_radius": np.full(N, 5.0), "evasion_distance": rng.uniform(100.0, 300.0, N),
        "gamma_max": np.full(N, 0.3), "common": rng.random(N) < 0.3,
        "weights": rng.uniform(0.0, 2.0, (N, 6)), "held": rng.random(N) < 0.2,
    }  # fmt: skip
    return f


def test_the_search_in_cells_gives_the_pictures_and_their_cell_order(two_threads):
    f = _world()
    (same, other), where = search_in_cells(f["pos"], f["swarm"], 300.0, K, (SAME, OTHER))
    want_s, want_o = mates_and_threats(f["pos"], f["swarm"], 300.0, K)
    order, rank = where.order, where.rank
    np.testing.assert_array_equal(rank[order], np.arange(N))
    for got, want, slots in ((same, want_s, where.idx[0]), (other, want_o, where.idx[1])):
        for a in ("idx", "dist", "count", "truncated"):
            np.testing.assert_array_equal(getattr(got, a), getattr(want, a))
        # row q: UAV order[q]'s row, each neighbour as its slot
        relabelled = np.where(got.idx >= 0, rank[np.maximum(got.idx, 0)], -1)
        np.testing.assert_array_equal(slots, relabelled[order])
        # the labels in cell order are int32 (the rows the search and rules stream), the
        # pictures in UAV order int64 as every other picture
        assert slots.dtype == np.int32 and got.idx.dtype == np.int64
    for p, want in enumerate((want_s, want_o)):  # the distances in cell order
        np.testing.assert_array_equal(where.dist[p], want.dist[order])
    np.testing.assert_array_equal(where.pos, f["pos"][order])
    one, w1 = search_in_cells(f["pos"], f["swarm"], 300.0, K, (SAME,))
    np.testing.assert_array_equal(one[0].idx, knn(f["pos"], f["swarm"], 300.0, K, SAME).idx)
    assert len(w1.idx) == 1
    # the rows in UAV order left out where not wanted; the cell order and truncated the same
    (no_s, with_o), w2 = search_in_cells(
        f["pos"], f["swarm"], 300.0, K, (SAME, OTHER), (False, True)
    )
    assert no_s.idx is None and no_s.dist is None and no_s.count is None
    np.testing.assert_array_equal(no_s.truncated, want_s.truncated)
    np.testing.assert_array_equal(with_o.idx, want_o.idx)
    np.testing.assert_array_equal(w2.idx[0], where.idx[0])
    with pytest.raises(ValueError, match="one rows flag per mode"):
        search_in_cells(f["pos"], f["swarm"], 300.0, K, (SAME,), (True, True))
    with pytest.raises(ValueError, match="more than 96"):
        search_in_cells(f["pos"][:50], f["swarm"][:50], 300.0, K, (SAME,))


def test_the_reorder_kernels_parallel_builds_are_numpy_indexing(two_threads):
    f = _world()
    rng = np.random.default_rng(1)
    order = rng.permutation(N).astype(np.int64)
    rank = np.empty(N, np.int64)
    rank[order] = np.arange(N)
    for fn in (cells._pack, cells._to_cells, cells._evasion_to_cells, cells._from_cells):
        width = 1 if fn.width is None else K
        assert N * (fn.cost + (0 if fn.width is None else width)) >= threads.STATE.min_work
    partner = f["partner"].copy()
    partner[:50] = np.arange(50)  # some UAVs their own partner: no partner
    out = [np.empty((N, 3)), np.empty(N, np.bool_), np.empty(N), np.empty(N), np.empty(N)]
    out += [np.empty((N, 3)), np.empty(N), np.empty(N), np.empty((N, 6)), np.empty(N, np.bool_)]
    rec = records(N, 16)
    assert rec.ctypes.data % 64 == 0 and rec.strides == (128, 8)
    cells._pack.parallel(
        f["psi"], f["gamma"], f["speed"], partner, f["target"], f["min_interval"],
        f["collision_radius"], f["weights"], f["held"], rec, rec.view(np.int64),
    )  # fmt: skip
    cells._to_cells.parallel(order, f["pos"], rec, rec.view(np.int64), *out)
    names = ("partner_pos", "partner_ok", "psi", "gamma", "speed", "target", "min_interval")
    names += ("collision_radius", "weights", "held")
    ok = (partner >= 0) & (partner != np.arange(N))
    for name, got in zip(names, out, strict=True):
        if name == "partner_ok":
            want = ok[order]
        elif name == "partner_pos":  # the partner's position, where there is one
            want, got = f["pos"][partner[order]][ok[order]], got[ok[order]]
        else:
            want = f[name][order]
        np.testing.assert_array_equal(got, want, err_msg=name)
    assert (~ok).sum() > 50  # both cases met
    ev = [np.empty(N, np.int64), np.empty(N, np.bool_), np.empty(N), np.empty(N)]
    cells._evasion_to_cells.parallel(
        order, f["swarm"], f["common"], f["evasion_distance"], f["gamma_max"], *ev
    )
    for got, want in zip(ev, (f["swarm"], f["common"], f["evasion_distance"], f["gamma_max"]),
                         strict=True):  # fmt: skip
        np.testing.assert_array_equal(got, want[order])
    idx = rng.integers(-1, N, (N, K))
    dist, count = rng.uniform(0.0, 500.0, (N, K)), rng.integers(0, K + 1, N)
    assert N * (neighbors._rows_to_uav.cost + K) >= threads.STATE.min_work
    back = [np.empty((N, K), np.int64), np.empty((N, K)), np.empty(N, np.int64)]
    neighbors._rows_to_uav.parallel(order, idx, dist, count, *back)
    for got, want in zip(back, (idx, dist, count), strict=True):  # row order[q] is row q
        np.testing.assert_array_equal(got[order], want)
    a, b = rng.normal(size=N), rng.normal(size=N)
    back_a, back_b = np.empty(N), np.empty(N)
    cells._from_cells.parallel(order, a, b, back_a, back_b)
    np.testing.assert_array_equal(back_a[order], a)
    np.testing.assert_array_equal(back_b[order], b)


def test_following_with_gathered_partners_is_the_rule_bit_for_bit(two_threads):
    # the cell-order step's following kernel (the partner's position per row) against the
    # rule's kernel (the partner read at its index) and the NumPy reference, parallel build
    f = _world(seed=5)
    partner = f["partner"].copy()
    partner[:50] = np.arange(50)  # oneself: no partner
    mates = knn(f["pos"], f["swarm"], 300.0, K, SAME)
    n = N
    assert n * following._kernel_gathered.cost >= threads.STATE.min_work
    ok = (partner >= 0) & (partner != np.arange(n))
    ppos = np.where(ok[:, None], f["pos"][np.maximum(partner, 0)], np.nan)
    got = np.empty(n), np.empty(n), np.empty(n, np.bool_)
    following._kernel_gathered.parallel(
        f["pos"], f["psi"], f["gamma"], mates.idx, ppos, ok, *got
    )  # fmt: skip
    want = np.empty(n), np.empty(n), np.empty(n, np.bool_)
    following._kernel.serial(f["pos"], f["psi"], f["gamma"], mates.idx, partner, *want)
    for x, y in zip(got, want, strict=True):
        assert x.tobytes() == y.tobytes()
    sense = SimpleNamespace(pos=f["pos"], psi=f["psi"], gamma=f["gamma"], mates=mates,
                            partner=partner)  # fmt: skip
    ref = following.following_reference(sense)
    np.testing.assert_allclose(got[0], ref.psi, atol=1e-12)
    np.testing.assert_array_equal(got[2], ref.active)
    assert got[2].mean() > 0.9


@pytest.mark.parametrize("silent", [None, "following", "evasion"])
def test_the_rules_in_cell_order_equal_the_fused_call_bit_for_bit(two_threads, silent):
    f = _world(seed=11)
    radius = 400.0
    (same, other), where = search_in_cells(f["pos"], f["swarm"], radius, K, (SAME, OTHER))
    quiet = np.zeros(6, np.bool_)
    if silent is not None:
        quiet[swarmguard.RULE_NAMES.index(silent)] = True
    args = (
        f["pos"], f["speed"], f["psi"], f["gamma"], f["swarm"], f["partner"], f["target"],
        f["min_interval"], f["collision_radius"],
    )  # fmt: skip
    rows = (np.empty((6, N)), np.empty((6, N)), np.empty((6, N), np.bool_))
    got = cells.rules_and_blend_cells(
        where, other, *args, f["evasion_distance"], f["gamma_max"], f["common"], quiet,
        f["weights"], (*rows, np.ones((6, N))), f["held"],
    )  # fmt: skip
    want_rows, want = rules_and_blend(
        f["pos"], None, f["speed"], f["psi"], f["gamma"], f["swarm"], same, f["partner"],
        f["target"], f["min_interval"], f["collision_radius"], other, f["evasion_distance"],
        f["gamma_max"], f["common"], quiet, f["weights"], None, f["held"],
    )  # fmt: skip
    for x, y in zip(got, want, strict=True):
        assert x.tobytes() == y.tobytes()  # bit for bit
    # the rows are left in cell order: the fused call's rows, reordered
    for x, y in zip(rows, want_rows, strict=False):
        np.testing.assert_array_equal(x, y[:, where.order])
    acted = want_rows[2].mean(axis=1)
    assert (acted[~quiet] > 0.01).all() and (acted[quiet] == 0).all()  # every rule run acted
    if silent != "evasion":
        assert want_rows[2][5].sum() > 100  # evasion acted for many: the threats were read


def test_the_rules_in_cell_order_refuse_threats_without_their_order():
    f = _world()
    (_, other), _ = search_in_cells(f["pos"], f["swarm"], 300.0, K, (SAME, OTHER))
    _, where = search_in_cells(f["pos"], f["swarm"], 300.0, K, (SAME,))
    rows = (np.empty((6, N)), np.empty((6, N)), np.empty((6, N), np.bool_), np.ones((6, N)))
    with pytest.raises(ValueError, match="threat picture"):
        cells.rules_and_blend_cells(
            where, other, f["pos"], f["speed"], f["psi"], f["gamma"], f["swarm"], f["partner"],
            f["target"], f["min_interval"], f["collision_radius"], f["evasion_distance"],
            f["gamma_max"], f["common"], None, f["weights"], rows,
        )  # fmt: skip


def test_the_overall_mechanism_share_visits_the_members_in_uav_order():
    # members 1 and 3 of swarm 0 need equally large heading changes the other way round: the
    # first in UAV order (member 1, +0.5) is flown by the others, whatever order the rows are in
    n = 6
    swarm = np.zeros(n, np.int64)
    psi = np.zeros(n)
    common = np.ones(n, np.bool_)
    out_psi = np.array([0.0, 0.5, 0.0, -0.5, 0.0, 0.0])  # exact after wrapping
    active = np.array([False, True, False, True, False, False])

    def share(order, visit):
        p, a, g = out_psi[order].copy(), active[order].copy(), np.ones(n)
        evasion._share(swarm[order], psi[order], common[order], p, a, g, 1, visit)
        return p

    in_order = share(np.arange(n), evasion._IN_ORDER)
    assert in_order[0] == 0.5
    order = np.array([3, 0, 1, 2, 4, 5])  # member 3 first in the rows
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(n)
    np.testing.assert_array_equal(share(order, rank), in_order[order])
    assert share(order, evasion._IN_ORDER)[1] == -0.5  # rows in their own order: the other one


def _head_on(mechanism: str, per_swarm: int = 400, safety: str = "off"):
    """Two swarms at the benchmark's density, head-on, overlapping by a fifth of their width at
    the start (mates and threats sensed at once); ``safety="filter"``: the decision layer's
    filter on 21^3 tables (read from the cache, or solved once)."""
    raw = swarmguard.load_scenario("head-on").model_dump()
    spread = 60.0 * math.ceil(math.sqrt(per_swarm))
    if safety != "off":
        raw["simulation"]["safety_grid"] = 21
    for i, s in enumerate(raw["swarms"][:2]):
        s["count"], s["spread"], s["mechanism"] = per_swarm, spread, mechanism
        s["safety"] = safety
        s["center"] = [0.8 * spread * i, 0.0, 100.0]
        s["heading_deg"] = 180.0 * i
        s["waypoints"] = [[1e5 * (1 - 2 * i), 0.0, 100.0]]
    raw["swarms"] = raw["swarms"][:2]
    return swarmguard.build(parse_scenario(raw))


def _fly(state, params, steps, backend="compiled"):
    out = []
    for _ in range(steps):
        state = swarmguard.step(state, params, backend=backend)
        out.append(state)
    return out


@pytest.mark.parametrize("mechanism, safety", [("member", "off"), ("overall", "off"),
                                               ("member", "filter")])  # fmt: skip
def test_steps_in_cell_order_equal_the_steps_without_and_the_reference(
    monkeypatch, mechanism, safety
):
    # with the filter the step asks the search for the mates' rows in UAV order too (the
    # filter reads them); without, only the threats' (the mechanisms' decision)
    state, params = _head_on(mechanism, safety=safety)
    calls = []
    fn = sim.rules_and_blend_cells

    def counted(*args):
        calls.append(1)
        return fn(*args)

    monkeypatch.setattr(sim, "rules_and_blend_cells", counted)
    monkeypatch.setattr(sim, "CELL_RULES_MIN_N", 97)  # the grid search's smallest N
    steps = 40
    a = _fly(state, params, steps)
    assert len(calls) == steps
    monkeypatch.setattr(sim, "CELL_RULES", False)
    b = _fly(state, params, steps)
    assert len(calls) == steps  # none of these
    r = _fly(state, params, 3, "reference")
    for x, y in zip(a, b, strict=True):
        fields = ("pos", "psi", "gamma", "waypoint", "partner", "mode", "knn_truncated")
        for f in fields + (("safety",) if safety != "off" else ()):
            u, v = getattr(x, f), getattr(y, f)
            assert u.dtype == v.dtype and u.tobytes() == v.tobytes(), f  # bit for bit
    for x, y in zip(a, r, strict=False):
        np.testing.assert_allclose(x.pos, y.pos, rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.angle(np.exp(1j * (x.psi - y.psi))), 0.0, atol=1e-9)
        np.testing.assert_array_equal(x.mode, y.mode)
    assert any((s.mode != 0).sum() > 50 for s in a)  # the mechanism switched: evasion in force


def _one_swarm(n: int):
    """benchmarks/step.py's workload: the single-swarm scenario scaled to n UAVs."""

    raw = swarmguard.load_scenario("single-swarm").model_dump()
    swarm = raw["swarms"][0]
    swarm["count"], swarm["spread"] = n, 60.0 * math.ceil(math.sqrt(n))
    swarm["waypoints"] = [[1e6, 0.0, 100.0]]
    return swarmguard.build(parse_scenario(raw))


def test_large_swarms_step_in_cell_order_with_one_or_two_threads(two_threads, monkeypatch):
    state, params = _one_swarm(N)
    monkeypatch.setattr(sim, "CELL_RULES_MIN_N", N)  # the step's own choice, at a test's size
    calls, fn = [], sim.rules_and_blend_cells
    monkeypatch.setattr(sim, "rules_and_blend_cells", lambda *a: calls.append(1) or fn(*a))
    runs = {}
    for threads_, cell in ((2, True), (1, True), (2, False)):
        threads.set_threads(threads_, tune=False)
        monkeypatch.setattr(sim, "CELL_RULES", cell)
        runs[threads_, cell] = _fly(state, params, 3)[-1]
    for f in ("pos", "psi", "gamma", "waypoint", "knn_truncated"):
        want = getattr(runs[2, False], f).tobytes()
        assert getattr(runs[2, True], f).tobytes() == want, f
        assert getattr(runs[1, True], f).tobytes() == want, f
    assert len(calls) == 6  # the runs in cell order took that path, the last one did not


def test_the_rules_in_cell_order_hand_the_share_the_uav_order(monkeypatch):
    # the overall mechanism's tie rule (the test above) needs the rows visited by rank
    f = _world(seed=3)
    (_, other), where = search_in_cells(f["pos"], f["swarm"], 400.0, K, (SAME, OTHER))
    seen = []
    share = evasion._share

    def recorded(*args):
        seen.append(args[-1])
        return share(*args)

    monkeypatch.setattr(evasion, "_share", recorded)
    rows = (np.empty((6, N)), np.empty((6, N)), np.empty((6, N), np.bool_), np.ones((6, N)))
    cells.rules_and_blend_cells(
        where, other, f["pos"], f["speed"], f["psi"], f["gamma"], f["swarm"], f["partner"],
        f["target"], f["min_interval"], f["collision_radius"], f["evasion_distance"],
        f["gamma_max"], f["common"], None, f["weights"], rows, f["held"],
    )  # fmt: skip
    assert len(seen) == 1 and seen[0] is where.rank
