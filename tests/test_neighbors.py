"""k nearest neighbours within a radius: compiled grid / brute force vs the cKDTree oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmguard.neighbors import (
    _BRUTE_FORCE_MAX_N,
    ANY,
    OTHER,
    SAME,
    knn,
    knn_reference,
    mates_and_threats,
)

MODES = {"SAME": SAME, "OTHER": OTHER, "ANY": ANY}


def brute_oracle(pos, group, radius, k, mode):
    """Independent O(N^2) NumPy oracle: sort candidates by (distance^2, index)."""
    pos = np.asarray(pos, dtype=float)
    n = pos.shape[0]
    group = np.broadcast_to(group, (n,))
    radius = np.broadcast_to(np.asarray(radius, dtype=float), (n,))
    diff = pos[None, :, :] - pos[:, None, :]
    d2 = diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1] + diff[..., 2] * diff[..., 2]
    ok = d2 <= (radius * radius)[:, None]
    ok &= ~np.eye(n, dtype=bool)
    same = group[:, None] == group[None, :]
    if mode == SAME:
        ok &= same
    elif mode == OTHER:
        ok &= ~same
    idx = np.full((n, k), -1, dtype=np.int64)
    dist = np.full((n, k), np.inf)
    for i in range(n):
        cand = np.flatnonzero(ok[i])
        cand = cand[np.lexsort((cand, d2[i, cand]))][:k]
        idx[i, : cand.size] = cand
        dist[i, : cand.size] = np.sqrt(d2[i, cand])
    return idx, dist


def truncation_oracle(pos, group, radius, k, mode):
    """``[N]`` bool: more than k candidates within the radius (independent O(N^2) count)."""
    pos = np.asarray(pos, dtype=float)
    n = pos.shape[0]
    group = np.broadcast_to(group, (n,))
    radius = np.broadcast_to(np.asarray(radius, dtype=float), (n,))
    diff = pos[None, :, :] - pos[:, None, :]
    d2 = (diff * diff).sum(-1)
    ok = (d2 <= (radius * radius)[:, None]) & ~np.eye(n, dtype=bool)
    same = group[:, None] == group[None, :]
    ok &= same if mode == SAME else ~same if mode == OTHER else True
    return ok.sum(axis=1) > k


def clustered_positions(rng, n, planar, scale=1000.0):
    """A mix of dense blobs and uniform scatter (exercises sparse and crowded grid cells)."""
    centers = rng.uniform(-scale, scale, (max(1, n // 40), 3))
    blob = centers[rng.integers(0, centers.shape[0], n)] + rng.normal(0.0, scale / 30, (n, 3))
    scatter = rng.uniform(-scale, scale, (n, 3))
    pos = np.where(rng.random(n)[:, None] < 0.6, blob, scatter)
    if planar:
        pos[:, 2] = 100.0
    return pos


def check_invariants(nb, pos, group, radius, k, mode):
    n = pos.shape[0]
    group = np.broadcast_to(group, (n,))
    radius = np.broadcast_to(np.asarray(radius, dtype=float), (n,))
    assert nb.idx.shape == (n, k)
    assert nb.dist.shape == (n, k)
    assert nb.idx.dtype == np.int64
    valid = nb.idx >= 0
    # -1 <=> inf padding, valid entries first, count = valid entries
    np.testing.assert_array_equal(valid, np.isfinite(nb.dist))
    np.testing.assert_array_equal(nb.count, valid.sum(axis=1))
    np.testing.assert_array_equal(valid, np.arange(k)[None, :] < nb.count[:, None])
    np.testing.assert_array_equal(nb.idx[~valid], -1)
    # sorted ascending (inf >= inf holds, so the padding passes)
    assert np.all(nb.dist[:, 1:] >= nb.dist[:, :-1])
    # no self, no duplicates
    assert not np.any(nb.idx == np.arange(n)[:, None])
    for i in range(n):
        row = nb.idx[i, : nb.count[i]]
        assert np.unique(row).size == row.size
    rows, cols = np.nonzero(valid)
    j = nb.idx[rows, cols]
    true_d = np.linalg.norm(pos[j] - pos[rows], axis=1)
    np.testing.assert_allclose(nb.dist[rows, cols], true_d, rtol=1e-12, atol=1e-9)
    assert np.all(true_d <= radius[rows] * (1 + 1e-12))
    if mode == SAME:
        assert np.all(group[j] == group[rows])
    elif mode == OTHER:
        assert np.all(group[j] != group[rows])


def assert_same_neighbors(a, b):
    np.testing.assert_array_equal(a.idx, b.idx)
    np.testing.assert_array_equal(a.truncated, b.truncated)
    np.testing.assert_array_equal(a.count, b.count)
    np.testing.assert_array_equal(np.isinf(a.dist), np.isinf(b.dist))
    fin = np.isfinite(a.dist)
    np.testing.assert_allclose(a.dist[fin], b.dist[fin], rtol=1e-12, atol=1e-9)


def test_threshold_is_where_the_tests_assume():
    assert _BRUTE_FORCE_MAX_N == 96


@pytest.mark.parametrize("n", [1, 2, 50, 96, 97, 400, 3000])
@pytest.mark.parametrize("mode", list(MODES))
@pytest.mark.parametrize("planar", [True, False])
def test_knn_matches_reference(n, mode, planar):
    mode = MODES[mode]
    k = 12
    for seed in range(2):
        rng = np.random.default_rng([n, mode, planar, seed])
        pos = clustered_positions(rng, n, planar)
        group = rng.integers(0, 3, n)
        radius = rng.uniform(50.0, 400.0, n)
        got = knn(pos, group, radius, k, mode)
        want = knn_reference(pos, group, radius, k, mode)
        assert_same_neighbors(got, want)
        check_invariants(got, pos, group, radius, k, mode)
        if n <= 400:
            idx, dist = brute_oracle(pos, group, radius, k, mode)
            np.testing.assert_array_equal(got.idx, idx)
            np.testing.assert_allclose(got.dist, dist, rtol=1e-12)
            want_over = truncation_oracle(pos, group, radius, k, mode)
            np.testing.assert_array_equal(got.truncated, want_over)
        if n >= 50:
            assert got.count.sum() > 0  # the case is not trivially empty


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 260),
    k=st.integers(1, 40),
    n_groups=st.integers(1, 4),
    mode=st.sampled_from([SAME, OTHER, ANY]),
    planar=st.booleans(),
    scale=st.sampled_from([1.0, 100.0, 1e4]),
    scalar_radius=st.booleans(),
)
def test_knn_matches_oracles_random(seed, n, k, n_groups, mode, planar, scale, scalar_radius):
    rng = np.random.default_rng(seed)
    pos = clustered_positions(rng, n, planar, scale)
    group = rng.integers(0, n_groups, n)
    radius = (
        float(scale * rng.uniform(0.01, 2.0)) if scalar_radius else scale * rng.uniform(0.0, 1.0, n)
    )
    got = knn(pos, group, radius, k, mode)
    assert_same_neighbors(got, knn_reference(pos, group, radius, k, mode))
    check_invariants(got, pos, group, radius, k, mode)
    idx, _ = brute_oracle(pos, group, radius, k, mode)
    np.testing.assert_array_equal(got.idx, idx)
    np.testing.assert_array_equal(got.truncated, truncation_oracle(pos, group, radius, k, mode))


@pytest.mark.parametrize("fn", [knn, knn_reference])
def test_single_uav_has_no_neighbors(fn):
    for mode in MODES.values():
        nb = fn(np.array([[1.0, 2.0, 3.0]]), 0, 1e9, 5, mode)
        np.testing.assert_array_equal(nb.idx, [[-1] * 5])
        assert np.all(np.isinf(nb.dist))
        np.testing.assert_array_equal(nb.count, [0])


@pytest.mark.parametrize("fn", [knn, knn_reference])
def test_two_uavs(fn):
    pos = np.array([[0.0, 0.0, 0.0], [30.0, 40.0, 0.0]])
    nb = fn(pos, 0, 100.0, 3, SAME)
    np.testing.assert_array_equal(nb.idx, [[1, -1, -1], [0, -1, -1]])
    np.testing.assert_allclose(nb.dist[:, 0], [50.0, 50.0])
    # different groups: SAME sees nobody, OTHER sees the other one
    assert np.all(fn(pos, [0, 1], 100.0, 3, SAME).idx == -1)
    np.testing.assert_array_equal(fn(pos, [0, 1], 100.0, 3, OTHER).idx[:, 0], [1, 0])
    # out of range
    assert np.all(fn(pos, 0, 49.999, 3, ANY).idx == -1)


def _boundary_case(n_far):
    # UAV 0 at the origin; UAV 1 at exactly the radius; UAV 2 just beyond; the rest far away
    r = 100.0
    near = np.array([[0.0, 0.0, 0.0], [r, 0.0, 0.0], [0.0, r * (1 + 1e-9), 0.0]])
    far = 1e5 + np.arange(n_far)[:, None] * np.array([[37.0, 11.0, 0.0]])
    return np.vstack([near, far]), r


@pytest.mark.parametrize("n_far", [0, 100])  # brute force and grid
@pytest.mark.parametrize("fn", [knn, knn_reference])
def test_neighbor_at_exactly_the_radius_counts(fn, n_far):
    pos, r = _boundary_case(n_far)
    nb = fn(pos, 0, r, 4, SAME)
    np.testing.assert_array_equal(nb.idx[0], [1, -1, -1, -1])
    assert nb.dist[0, 0] == r
    np.testing.assert_array_equal(nb.idx[1, :1], [0])


@pytest.mark.parametrize("n_far", [0, 100])
@pytest.mark.parametrize("fn", [knn, knn_reference])
def test_per_uav_radius(fn, n_far):
    pos, _ = _boundary_case(n_far)
    radius = np.full(pos.shape[0], 10.0)
    radius[0] = 1000.0  # only UAV 0 reaches the others
    nb = fn(pos, 0, radius, 4, SAME)
    np.testing.assert_array_equal(nb.idx[0], [1, 2, -1, -1])
    assert np.all(nb.idx[1:] == -1)


@pytest.mark.parametrize("n", [4, 97])
@pytest.mark.parametrize("fn", [knn, knn_reference])
def test_k_larger_than_n(fn, n):
    rng = np.random.default_rng(n)
    pos = rng.uniform(0.0, 10.0, (n, 3))
    k = 2 * n + 3
    nb = fn(pos, 0, 1e3, k, ANY)
    np.testing.assert_array_equal(nb.count, n - 1)
    assert np.all(nb.idx[:, n - 1 :] == -1)
    assert np.all(np.isinf(nb.dist[:, n - 1 :]))
    for i in range(n):
        np.testing.assert_array_equal(np.sort(nb.idx[i, : n - 1]), np.delete(np.arange(n), i))
    check_invariants(nb, pos, np.zeros(n, dtype=np.int64), 1e3, k, ANY)


def test_k_one_is_the_nearest():
    rng = np.random.default_rng(11)
    for n in (30, 500):
        pos = rng.uniform(-100.0, 100.0, (n, 3))
        nb = knn(pos, 0, 1e6, 1, ANY)
        d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        np.testing.assert_array_equal(nb.idx[:, 0], d.argmin(axis=1))


@pytest.mark.parametrize("n_each", [30, 200, 1500])
@pytest.mark.parametrize("planar", [True, False])
def test_widely_separated_clusters(n_each, planar):
    rng = np.random.default_rng([n_each, planar])
    a = rng.uniform(-300.0, 300.0, (n_each, 3))
    b = rng.uniform(-300.0, 300.0, (n_each, 3)) + np.array([1e6, 0.0, 0.0])
    pos = np.vstack([a, b])
    if planar:
        pos[:, 2] = 50.0
    group = np.repeat([0, 1], n_each)
    n = pos.shape[0]
    for mode in MODES.values():
        for radius in (150.0, 2e6):
            got = knn(pos, group, radius, 8, mode)
            assert_same_neighbors(got, knn_reference(pos, group, radius, 8, mode))
            check_invariants(got, pos, group, radius, 8, mode)
            if mode == OTHER:
                # the other group is 1e6 m away: nobody in range at 150 m, all full at 2e6 m
                expected = 0 if radius < 1e6 else 8
                np.testing.assert_array_equal(got.count, expected)
            else:
                # the nearest neighbours are always in one's own cluster
                own = np.arange(n) // n_each
                rows, cols = np.nonzero(got.idx >= 0)
                assert np.all(got.idx[rows, cols] // n_each == own[rows])
                if radius > 1e6:
                    np.testing.assert_array_equal(got.count, 8)


def test_coincident_uavs():
    # several UAVs at one point (distance 0) plus others: no self, the coincident ones first
    pos = np.vstack([np.zeros((4, 3)), np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])])
    for fn in (knn, knn_reference):
        nb = fn(pos, 0, 10.0, 5, SAME)
        np.testing.assert_array_equal(np.sort(nb.idx[0, :3]), [1, 2, 3])
        np.testing.assert_array_equal(nb.dist[0, :3], 0.0)
        np.testing.assert_array_equal(nb.idx[0, 3:], [4, 5])


def test_invalid_input_raises():
    with pytest.raises(ValueError, match="N, 3"):
        knn(np.zeros((3, 2)), 0, 1.0, 2)
    with pytest.raises(ValueError, match="k >= 1"):
        knn(np.zeros((3, 3)), 0, 1.0, 0)


CROSS = np.array(
    [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]]
)


@pytest.mark.parametrize("k", [1, 2, 4])
def test_knn_breaks_ties_by_index(k):
    # Neighbors documents "nearest first (ties by index)"; in the cross every UAV has tied mates
    nb = knn(CROSS, 0, 5.0, k, SAME)
    idx, _ = brute_oracle(CROSS, 0, 5.0, k, SAME)
    np.testing.assert_array_equal(nb.idx, idx)
    np.testing.assert_array_equal(nb.idx[0], [1, 2, 3, 4][:k])
    np.testing.assert_array_equal(nb.idx[4], [0, 1, 3, 2][:k])


@pytest.mark.parametrize("n", [60, 300])  # brute force and grid
def test_knn_ties_on_a_lattice_match_the_brute_oracle(n):
    rng = np.random.default_rng(n)
    pos = np.round(rng.uniform(0.0, 6.0, (n, 3))) * 50.0  # many exact ties and coincident UAVs
    group = rng.integers(0, 2, n)
    for mode in MODES.values():
        for radius in (50.0, 100.0, 1e4):
            nb = knn(pos, group, radius, 7, mode)
            idx, _ = brute_oracle(pos, group, radius, 7, mode)
            np.testing.assert_array_equal(nb.idx, idx)


def test_reference_breaks_ties_by_index():
    # The oracle must honour the same documented tie rule as knn, or step(backend="reference")
    # senses different mates than the compiled backend whenever two mates are equidistant
    # (symmetric formations). cKDTree returns tied neighbours in tree order, not index order.
    # With k = 2, UAV 4 at (-1, 0, 0) has mates 1 and 3 tied at sqrt(2): the rule picks 1.
    nb = knn_reference(CROSS, 0, 5.0, 2, SAME)
    idx, _ = brute_oracle(CROSS, 0, 5.0, 2, SAME)
    np.testing.assert_array_equal(nb.idx, idx)


@pytest.mark.parametrize("n", [1, 2, 11, _BRUTE_FORCE_MAX_N, _BRUTE_FORCE_MAX_N + 1, 400])
def test_mates_and_threats_is_both_pictures_in_one_call(n):
    from swarmguard.neighbors import mates_and_threats_reference

    rng = np.random.default_rng(n)
    pos = rng.uniform(0, 300, (n, 3))
    pos[:3] = pos[0]  # a few coincident UAVs: ties broken by index in both paths
    group = rng.integers(0, 3, n)
    radius = rng.uniform(50, 150, n)
    got = mates_and_threats(pos, group, radius, 5)
    want = (knn(pos, group, radius, 5, SAME), knn(pos, group, radius, 5, OTHER))
    oracle = mates_and_threats_reference(pos, group, radius, 5)
    for g, w, o in zip(got, want, oracle, strict=True):
        np.testing.assert_array_equal(g.idx, w.idx)
        np.testing.assert_array_equal(g.dist, w.dist)
        np.testing.assert_array_equal(g.count, w.count)
        np.testing.assert_array_equal(g.count, o.count)
        np.testing.assert_array_equal(g.truncated, w.truncated)
        np.testing.assert_array_equal(g.truncated, o.truncated)
        np.testing.assert_allclose(g.dist, o.dist, rtol=1e-12)


@pytest.mark.parametrize("fn", [knn, knn_reference])
@pytest.mark.parametrize("n", [14, _BRUTE_FORCE_MAX_N + 4, 500])
def test_truncation_at_k_is_reported(fn, n):
    # a tight cluster of n inside the radius: every UAV has n - 1 > k candidates and keeps k
    rng = np.random.default_rng(n)
    pos = rng.uniform(0.0, 50.0, (n, 3))
    nb = fn(pos, 0, 500.0, 12, SAME)
    assert nb.truncated.dtype == np.bool_ and nb.truncated.shape == (n,)
    assert nb.truncated.all() and (nb.count == 12).all()
    # exactly k within the radius is not truncated; k - 1 neither
    nb = fn(pos[:13], 0, 500.0, 12, SAME)
    assert not nb.truncated.any() and (nb.count == 12).all()
    # one far UAV, one lone UAV of another group: neither is truncated
    far = np.vstack([pos, [[1e5, 0.0, 0.0]]])
    group = np.r_[np.zeros(n, np.int64), 1]
    nb = fn(far, group, 500.0, 12, SAME)
    assert nb.truncated[:n].all() and not nb.truncated[n]
    threats = fn(far, group, 500.0, 12, OTHER)
    assert not threats.truncated.any()


@pytest.mark.parametrize("n", [300, 3000])
def test_grid_truncation_matches_the_reference_at_the_k_boundary(n):
    # a lattice with spacing 10 and radii where many UAVs have exactly k, k + 1 or k - 1
    # candidates: the grid search must not stop before it has told "exactly k" from "more"
    side = round(n**0.5)
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side), indexing="ij"), -1).reshape(-1, 2)
    pos = np.c_[10.0 * g, np.zeros(len(g))]
    # interior UAVs have 4, 8, 12 and 20 candidates at these radii: k one below (truncated
    # inside, not at the edges) and exactly at the count (never truncated)
    for m, r in [(4, 10.0), (8, 14.2), (12, 20.0), (20, 22.4)]:
        for k in (m - 1, m):
            got, want = knn(pos, 0, r, k, SAME), knn_reference(pos, 0, r, k, SAME)
            np.testing.assert_array_equal(got.truncated, want.truncated)
            np.testing.assert_array_equal(got.truncated, truncation_oracle(pos, 0, r, k, SAME))
            if k < m:
                assert got.truncated.any() and not got.truncated.all()
            else:
                assert not got.truncated.any() and (got.count == k).any()


def _box_cells(pos, radius, k):
    """Cells of the box the compiled set-up bins ``pos`` into, and its counting sort's capacity."""
    from swarmguard.neighbors import _DENSE_CELLS_PER_UAV, _cell_size

    n = pos.shape[0]
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    h = _cell_size(n, hi - lo, radius, k)
    cells = int(np.prod(np.floor((hi - lo) / h).astype(np.int64) + 1))
    return cells, _DENSE_CELLS_PER_UAV * n + 1024


@pytest.mark.parametrize("layout", ["dense", "sparse"])
def test_both_cell_sorts_of_the_set_up_match_the_reference(layout):
    """The compiled set-up sorts by counting over the box's cells (dense box) or by a merge sort
    of the keys (sparse box: two swarms 100 km apart); both give the reference's neighbours, and
    a second call of the same N (reused workspace) on other positions is right too."""
    rng = np.random.default_rng(3)
    n, k, radius = 3000, 12, 200.0
    group = rng.integers(0, 2, n)
    for _ in range(2):
        pos = rng.uniform(-1500.0, 1500.0, (n, 3))
        if layout == "sparse":
            pos[: n // 2, 0] += 1e5
        cells, capacity = _box_cells(pos, radius, k)
        assert (cells <= capacity) == (layout == "dense"), (cells, capacity)
        for mode in (SAME, OTHER):
            got = knn(pos, group, radius, k, mode)
            assert_same_neighbors(got, knn_reference(pos, group, radius, k, mode))
        both = mates_and_threats(pos, group, radius, k)  # one set-up for the two pictures
        assert_same_neighbors(both[0], knn(pos, group, radius, k, SAME))
        assert_same_neighbors(both[1], knn(pos, group, radius, k, OTHER))


def packed_positions(rng, n, n_clusters, planar, spacing, gap, lattice):
    """Tight clusters far apart (the packed worlds of ``experiment encounters``): ``n`` UAVs in
    ``n_clusters`` swarms of ``spacing`` [m] spacing, ``gap`` [m] apart, on a jittered lattice
    or (``lattice``) on distinct sites of it, for many exact ties. Groups: one per cluster, and a
    few strays of other groups inside each (the encounters' intruders)."""
    dim = 2 if planar else 3
    home = rng.integers(0, n_clusters, n)
    centres = np.zeros((n_clusters, 3))
    centres[:, 0] = gap * (np.arange(n_clusters) % 4)
    centres[:, 1] = gap * (np.arange(n_clusters) // 4)
    side = math.ceil((2 * n) ** (1 / dim))  # room for every UAV of one cluster on its own site
    sites = rng.permutation(side**dim)
    cell = np.zeros((n, 3))
    for c in range(n_clusters):  # distinct sites within a cluster: no coincident UAVs
        own = np.flatnonzero(home == c)
        s = sites[: own.size]
        cell[own, 0], cell[own, 1] = s % side, (s // side) % side
        if dim == 3:
            cell[own, 2] = s // (side * side)
    off = cell * spacing if lattice else (cell + rng.normal(0.0, 0.25, (n, 3))) * spacing
    pos = centres[home] + off
    if planar:
        pos[:, 2] = 300.0
    group = home.copy()
    stray = rng.random(n) < 0.1
    group[stray] = rng.integers(0, n_clusters + 2, int(stray.sum()))
    return pos, group


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(_BRUTE_FORCE_MAX_N + 1, 700),
    n_clusters=st.integers(1, 9),
    k=st.sampled_from([1, 2, 5, 12]),
    mode=st.sampled_from([SAME, OTHER, ANY]),
    planar=st.booleans(),
    lattice=st.booleans(),
    spacing=st.sampled_from([5.0, 20.0, 60.0]),
    per_uav=st.booleans(),
)
def test_knn_on_clusters_far_apart_matches_the_oracle(
    seed, n, n_clusters, k, mode, planar, lattice, spacing, per_uav
):
    """Issue 15: swarms tens of km apart make a box of far more cells than UAVs (the sparse
    set-up: occupied cells found by hashing), each swarm a few cells; the results are the
    oracle's, ties and truncation flags included, at radii across the cell sizes."""
    rng = np.random.default_rng(seed)
    pos, group = packed_positions(rng, n, n_clusters, planar, spacing, 3e4, lattice)
    for r in (spacing, 4.0 * spacing, 500.0):
        radius = rng.choice([0.5 * r, r, 2.0 * r], n) if per_uav else r
        got = knn(pos, group, radius, k, mode)
        assert_same_neighbors(got, knn_reference(pos, group, radius, k, mode))
        idx, _ = brute_oracle(pos, group, radius, k, mode)
        np.testing.assert_array_equal(got.idx, idx)
        np.testing.assert_array_equal(got.truncated, truncation_oracle(pos, group, radius, k, mode))


def test_packed_worlds_take_the_hashed_sparse_path():
    """The clusters' test above is about the sparse set-up: its box has more cells than the
    counting sort's capacity."""
    rng = np.random.default_rng(1)
    pos, _ = packed_positions(rng, 300, 4, True, 20.0, 3e4, False)
    cells, capacity = _box_cells(pos, 20.0, 12)
    assert cells > capacity


@pytest.fixture
def parallel_grid(monkeypatch):
    """Every kernel on its parallel build, whatever the size (two threads)."""
    import numba

    from swarmguard import threads

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs 2 Numba threads")
    before = (threads.get_threads(), threads.STATE.tune)
    threads.set_threads(2, tune=False)
    monkeypatch.setattr(threads.STATE, "min_work", 1)
    yield
    threads.set_threads(before[0], tune=before[1])


@pytest.mark.parametrize("planar", [True, False])
def test_knn_on_clusters_far_apart_parallel_build(parallel_grid, planar):
    """The same on the grid kernel's parallel build (and the set-up's), clusters far apart."""
    from swarmguard import threads

    assert threads.STATE.parallel and threads.STATE.min_work == 1  # every dispatch: parallel
    rng = np.random.default_rng([7, planar])
    for seed in range(3):
        pos, group = packed_positions(rng, 900, 6, planar, 20.0, 3e4, seed == 0)
        radius = rng.choice([20.0, 150.0, 500.0], pos.shape[0])
        for mode in MODES.values():
            for k in (2, 12):
                got = knn(pos, group, radius, k, mode)
                assert_same_neighbors(got, knn_reference(pos, group, radius, k, mode))


@pytest.mark.parametrize("n", [40, 600])  # brute force and grid pictures
@pytest.mark.parametrize("planar", [True, False])
def test_narrowed_pictures_are_the_narrower_searches(n, planar):
    """From ``mates_and_threats`` at R and K: the ANY search at radius <= R and k <= K, and each
    picture alone its own mode's search, identical (idx, dist, count), ties included; and the
    NumPy reference agrees."""
    from swarmguard.neighbors import narrowed, narrowed_reference

    rng = np.random.default_rng([n, planar])
    for lattice in (False, True):
        pos, group = packed_positions(rng, n, 3, planar, 20.0, 2e3, lattice)
        wide = rng.uniform(200.0, 600.0, n)
        pics = mates_and_threats(pos, group, wide, 12)
        for r, k in [(20.0, 2), (200.0, 1), (wide, 12), (0.5 * wide, 5)]:
            for sub, mode in [(pics, ANY), (pics[:1], SAME), (pics[1:], OTHER)]:
                got = narrowed(pos, sub, r, k)
                want = knn(pos, group, r, k, mode)
                np.testing.assert_array_equal(got.idx, want.idx)
                np.testing.assert_array_equal(got.dist, want.dist)
                np.testing.assert_array_equal(got.count, want.count)
                ref = narrowed_reference(pos, sub, r, k)
                np.testing.assert_array_equal(ref.idx, want.idx)
                np.testing.assert_array_equal(ref.dist, want.dist)
                if r is wide:
                    assert want.count.sum() > 0  # not trivially empty


def test_narrowed_needs_one_or_two_pictures():
    from swarmguard.neighbors import narrowed

    pos = np.zeros((3, 3))
    pic = knn(pos, 0, 1.0, 2, ANY)
    with pytest.raises(ValueError, match="one or two"):
        narrowed(pos, (pic, pic, pic), 1.0, 1)
