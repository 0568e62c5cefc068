"""The k-NN set-up's and the input check's parallel kernels (issue 15), above their parallel
thresholds, against NumPy: the bounds, the cell keys, the reorder by cell and the check of the
state's values; and the whole search at that size against the cKDTree oracle on two threads.

test_parallel.py flies N = 2,400, where these cheap kernels (cost 1–2 per UAV) still run their
serial builds; here N = 30,000 is above every one of their thresholds."""

from __future__ import annotations

import dataclasses
import importlib
import math

import numpy as np
import pytest

from swarmguard import neighbors, threads
from swarmguard.arrays import records
from swarmguard.neighbors import SAME, knn, knn_reference

N = 30_000
K = 12
#: the module (``swarmguard.simulate`` is also the package's function of that name)
simulate = importlib.import_module("swarmguard.simulate")


def _swarm(seed: int = 5):
    """N UAVs scattered over a box at step.py's density (a 60 m lattice), in random index
    order; two groups."""
    rng = np.random.default_rng(seed)
    side = 60.0 * math.ceil(math.sqrt(N))
    pos = np.column_stack(
        [rng.uniform(0, side, N), rng.uniform(0, side, N), rng.uniform(90, 110, N)]
    )
    return pos, rng.integers(0, 2, N).astype(np.int64), np.full(N, 500.0)


@pytest.mark.parametrize("name", ["_bounds", "_cell_keys", "_gather", "_invert"])
def test_the_set_up_kernels_go_parallel_at_this_size(name, two_threads):
    fn = getattr(neighbors, name)
    assert N * fn.cost >= threads.STATE.min_work  # the dispatch picks the parallel build here


def test_bounds_parallel_build_is_numpy_min_and_max():
    pos, _, _ = _swarm()
    lo, hi = np.empty(3), np.empty(3)
    neighbors._bounds.parallel(pos, lo, hi)
    np.testing.assert_array_equal(lo, pos.min(axis=0))
    np.testing.assert_array_equal(hi, pos.max(axis=0))


def test_cell_keys_and_gather_parallel_builds_match_numpy():
    pos, group, radius = _swarm()
    lo, h = pos.min(axis=0), 137.0
    ncell = np.floor((pos.max(axis=0) - lo) / h).astype(np.int64) + 1
    key, rec = np.empty(N, np.int64), records(N, 8)
    assert rec.ctypes.data % 64 == 0 and rec.strides == (64, 8)  # a record a cache line
    neighbors._cell_keys.parallel(pos, group, radius, h, lo, ncell, key, rec, rec.view(np.int64))
    c = np.minimum(np.floor((pos - lo) / h).astype(np.int64), ncell - 1)
    want = (c[:, 0] * ncell[1] + c[:, 1]) * ncell[2] + c[:, 2]
    np.testing.assert_array_equal(key, want)
    order = np.argsort(key, kind="stable")
    spos, sgroup, sr2, srad = np.empty((N, 3)), np.empty(N, np.int64), np.empty(N), np.empty(N)
    scell, rank = np.empty((N, 3), np.int64), np.empty(N, np.int64)
    neighbors._gather.parallel(
        order, rec, rec.view(np.int64), h, lo, ncell, spos, sgroup, sr2, srad, scell
    )
    assert N * neighbors._invert.cost >= threads.STATE.min_work
    neighbors._invert.parallel(order, rank)
    np.testing.assert_array_equal(rank[order], np.arange(N))
    np.testing.assert_array_equal(spos, pos[order])
    np.testing.assert_array_equal(sgroup, group[order])
    np.testing.assert_array_equal(srad, radius[order])
    np.testing.assert_array_equal(sr2, radius[order] ** 2)
    np.testing.assert_array_equal(scell, c[order])


def test_sort_keys_counting_sort_leaves_each_cell_run_end():
    rng = np.random.default_rng(2)
    m = 5_000
    key = rng.integers(0, m, N).astype(np.int64)
    order, ids = np.empty(N, np.int64), np.empty(N, np.int64)
    starts, counts = np.empty(N + 1, np.int64), np.empty(4 * N + 1025, np.int64)
    n_ids = neighbors._sort_keys(key, m, order, ids, starts, counts)
    np.testing.assert_array_equal(order, np.argsort(key, kind="stable"))
    occupied, first = np.unique(key[order], return_index=True)
    assert n_ids == occupied.size
    np.testing.assert_array_equal(ids[:n_ids], occupied)
    np.testing.assert_array_equal(starts[:n_ids], first)
    # the search reads cell c's run as [counts[c - 1], counts[c]) in a dense box
    np.testing.assert_array_equal(counts[:m], np.cumsum(np.bincount(key, minlength=m)))


def test_knn_above_every_set_up_threshold_matches_the_oracle(two_threads):
    pos, group, radius = _swarm(seed=9)
    got = knn(pos, group, radius, K, SAME)
    want = knn_reference(pos, group, radius, K, SAME)
    np.testing.assert_array_equal(got.idx, want.idx)
    np.testing.assert_allclose(got.dist, want.dist, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(got.count, want.count)
    np.testing.assert_array_equal(got.truncated, want.truncated)


def _state(n: int):
    """benchmarks/step.py's workload: the single-swarm scenario scaled to n UAVs."""
    import swarmguard
    from swarmguard.scenario import parse_scenario

    raw = swarmguard.load_scenario("single-swarm").model_dump()
    swarm = raw["swarms"][0]
    swarm["count"], swarm["spread"] = n, 60.0 * math.ceil(math.sqrt(n))
    swarm["waypoints"] = [[1e6, 0.0, 100.0]]
    return swarmguard.build(parse_scenario(raw))


@pytest.mark.parametrize(
    "field, index, value",
    [("pos", (N - 1, 2), np.nan), ("speed", 17_001, 0.0), ("swarm", 25_000, 3),
     ("partner", 12_345, N), ("waypoint", 29_999, -2), ("psi", 0, np.inf)],
)  # fmt: skip
def test_the_parallel_input_check_finds_one_bad_value_anywhere(field, index, value, two_threads):
    state, params = _state(N)
    assert N * simulate._any_bad.cost >= threads.STATE.min_work
    simulate.check_inputs(state, params)  # a good state passes
    bad = getattr(state, field).copy()
    bad[index] = value
    broken = dataclasses.replace(state, **{field: bad})
    args = (
        broken.pos, broken.psi, broken.gamma, broken.speed, broken.swarm, broken.waypoint,
        broken.partner, params.waypoint_last, int(params.n_swarms),
        int(params.waypoints.shape[0]),
    )  # fmt: skip
    assert simulate._any_bad.parallel(*args) and simulate._any_bad.serial(*args)
    with pytest.raises(ValueError, match=f"state.{field}"):
        simulate.check_inputs(broken, params)
