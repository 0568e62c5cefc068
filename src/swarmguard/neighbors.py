"""Who senses whom: the k nearest UAVs within a radius, as index arrays.

Each UAV senses at most ``k`` members (the nearest ones) within its detection distance. The seed lets a
UAV sense *every* member within the detection distance; bounding the count by ``k`` (a sensor / datalink
capacity, as in topological flocking models) keeps one step O(N k) instead of O(N^2) for dense swarms
and is exact whenever no UAV has more than ``k`` members in range (see docs/model.md).

The compiled search bins UAVs into cubic cells (cell id -> sorted run of UAVs), then visits cells in
growing Chebyshev shells around each UAV and stops as soon as the k-th candidate is closer than any
unvisited cell can be. Small swarms use a direct O(N^2) scan. :func:`knn_reference` is the SciPy
``cKDTree`` oracle.
"""

from __future__ import annotations

import functools
import math
import threading
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ._jit import jit, kernel, prange
from .arrays import Bools, Distances, Ids, Positions, records

__all__ = [
    "ANY",
    "OTHER",
    "SAME",
    "CellOrder",
    "Neighbors",
    "knn",
    "knn_reference",
    "mates_and_threats",
    "mates_and_threats_reference",
    "narrowed",
    "narrowed_reference",
    "search_in_cells",
]

#: which UAVs count as neighbours of UAV i: same group, other groups only, or any.
SAME, OTHER, ANY = 0, 1, 2
_BRUTE_FORCE_MAX_N = 96


@dataclass(frozen=True, eq=False)
class CellOrder:
    """The pictures of one grid search relabelled into its cell order (UAVs sorted by their
    grid cell, so that the UAVs of one cell, and mostly the members of one neighbourhood, are
    next to each other): the step reorders its per-UAV arrays by ``order`` and runs the rules on
    them, whose neighbour reads then fall on nearby rows (issue 15: at N = 1,000,000 a read by
    UAV index misses every cache). From :func:`search_in_cells`; its arrays are the thread's
    search workspace, valid until the thread's next search (nothing outside the step keeps
    them).

    Attributes:
        order: ``[N]`` int64, cell-order slot -> UAV index.
        rank: ``[N]`` int64, UAV index -> slot (``rank[order] = arange(N)``); worked out on
            first use (a scattered write per UAV that the step needs only for the overall
            mechanism's shared choice), into ``rank_buffer``.
        idx: per picture searched, ``[N, k]`` int32: row q is the picture's row of UAV
            ``order[q]`` with each neighbour j given as its slot ``rank[j]`` (same entries, same
            order; -1 padding).
        dist: per picture, ``[N, k]`` [m]: row q is the picture's ``dist`` row of UAV
            ``order[q]``.
        pos: ``[N, 3]`` [m], the positions searched, row q that of UAV ``order[q]`` (the rules'
            positions in cell order, already gathered by the search's set-up).
    """

    order: Ids
    idx: tuple[Ids, ...]
    dist: tuple[Distances, ...]
    pos: Positions
    rank_buffer: Ids

    @functools.cached_property
    def rank(self) -> Ids:
        _invert(self.order, self.rank_buffer)
        return self.rank_buffer


@dataclass(frozen=True, eq=False)
class Neighbors:
    """The k nearest neighbours of every UAV.

    Attributes:
        idx: ``[N, k]`` int64 neighbour indices, nearest first (ties by index), -1 padding.
        dist: ``[N, k]`` distances [m], ``inf`` padding.
        count: ``[N]`` number of valid entries per row. (``idx``, ``dist`` and ``count`` are
            None in a picture of :func:`search_in_cells` whose rows in UAV order were not
            asked for: the step's mates without a safety filter.)
        truncated: ``[N]`` bool, more than ``k`` candidates lay within the radius: the row holds the
            k nearest and the others were dropped (the capacity bound of docs/model.md §3). Like
            jax-md's ``did_buffer_overflow``, the search reports it instead of hiding it. None
            where a caller built the record by hand.
    """

    idx: Ids
    dist: Distances
    count: Ids
    truncated: Bools | None = None


@jit(inline="always")
def _insert(idx, d2out, i, k, j, d2):
    """Insert candidate (j, d2) into row i of the sorted top-k (ties broken by smaller index);
    returns the slot it took, or -1 when the row keeps closer ones."""
    last = k - 1
    if idx[i, last] >= 0 and (d2 > d2out[i, last] or (d2 == d2out[i, last] and j > idx[i, last])):
        return -1
    m = last
    while m > 0 and (
        idx[i, m - 1] < 0 or d2 < d2out[i, m - 1] or (d2 == d2out[i, m - 1] and j < idx[i, m - 1])
    ):
        idx[i, m] = idx[i, m - 1]
        d2out[i, m] = d2out[i, m - 1]
        m -= 1
    idx[i, m] = j
    d2out[i, m] = d2
    return m


@jit(inline="always")
def _insert_with(idx, d2out, i, k, j, d2, slots, qi, q):
    """:func:`_insert`, and row ``qi`` of ``slots`` (when it has rows) kept in step with row i:
    the candidate's entry there is ``q`` (the grid search's cell-order labels). Separate from
    :func:`_insert`, which the small-N scans call for every candidate: an empty ``slots`` view
    made per call there cost about 2 µs of a 10-UAV step (benchmarks/README.md)."""
    m = _insert(idx, d2out, i, k, j, d2)
    if m >= 0 and slots.shape[0] > 0:
        for t in range(k - 1, m, -1):  # the same shift as the row's
            slots[qi, t] = slots[qi, t - 1]
        slots[qi, m] = q


@jit
def _scan(pos, group, radius, mode, split, idx_a, d2_a, seen_a, idx_b, d2_b, seen_b):
    """Direct O(N^2) scan for small N. ``split`` False: the neighbours ``mode`` admits go to
    ``a``; True: same-group neighbours go to ``a`` and the others to ``b``. ``seen_*[i]`` counts
    every candidate within the radius (kept or dropped)."""
    n, k = pos.shape[0], idx_a.shape[1]
    for i in range(n):
        r2 = radius[i] * radius[i]
        for j in range(n):
            if j == i:
                continue
            same = group[j] == group[i]
            if not split and ((mode == 0 and not same) or (mode == 1 and same)):
                continue
            dx = pos[j, 0] - pos[i, 0]
            dy = pos[j, 1] - pos[i, 1]
            dz = pos[j, 2] - pos[i, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 <= r2:
                if split and not same:
                    seen_b[i] += 1
                    _insert(idx_b, d2_b, i, k, j, d2)
                else:
                    seen_a[i] += 1
                    _insert(idx_a, d2_a, i, k, j, d2)


@jit
def _brute(pos, group, radius, mode, k):
    """:func:`_scan` for one mode, allocating and finishing its own outputs (one call)."""
    n = pos.shape[0]
    idx = np.full((n, k), -1, dtype=np.int64)
    d2out = np.full((n, k), np.inf)
    count = np.zeros(n, dtype=np.int64)
    seen = np.zeros(n, dtype=np.int64)
    _scan(pos, group, radius, mode, False, idx, d2out, seen, idx[:0], d2out[:0], seen[:0])
    _finish(d2out, idx, count)
    return idx, d2out, count, seen > k


@jit
def _brute_both(pos, group, radius, k):
    """:func:`_scan` for SAME and OTHER at once (one call for both pictures)."""
    n = pos.shape[0]
    idx_s, idx_o = np.full((n, k), -1, dtype=np.int64), np.full((n, k), -1, dtype=np.int64)
    d2_s, d2_o = np.full((n, k), np.inf), np.full((n, k), np.inf)
    count_s, count_o = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    seen_s, seen_o = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    _scan(pos, group, radius, 0, True, idx_s, d2_s, seen_s, idx_o, d2_o, seen_o)
    _finish(d2_s, idx_s, count_s)
    _finish(d2_o, idx_o, count_o)
    return idx_s, d2_s, count_s, seen_s > k, idx_o, d2_o, count_o, seen_o > k


@jit(inline="always")
def _side(far, lo, p, c, r, h, n):
    """``min(far, ...)`` of the gaps, along one axis, from ``p`` (in cell ``c`` of ``n``) to the
    cells just outside shell ``r`` on either side that lie in the grid, floored at 0 (the
    cell gaps of :func:`_grid_kernel`, written the same way)."""
    a = c + r + 1
    if a <= n - 1:
        far = min(far, lo + a * h - p)
    a = c - r - 1
    if a >= 0:
        far = min(far, p - (lo + (a + 1) * h))
    return max(far, 0.0)


@kernel(cost=4, width=15)  # the cells around a UAV, each candidate in them
def _grid_kernel(
    spos,
    sgroup,
    r2,
    radius,
    mode,
    h,
    lo,
    cell,
    ids,
    starts,
    ends,
    table,
    bits,
    order,
    ncell,
    idx,
    d2out,
    over,
    count,
    slots,
):
    # UAVs are visited, and candidates read, in cell order (``spos``, ``sgroup`` are sorted by cell):
    # the candidates of neighbouring UAVs then share cache lines, which is most of the speed.
    # ``over[i]``: more than k candidates within the radius. Until one beyond the k kept is seen,
    # the search goes on over every cell within the radius (to tell "exactly k" from "more").
    # ``slots`` ``[N, k]`` (or no rows: not wanted): row qi, the row of UAV i = order[qi] with
    # the neighbours' cell-order slots q in place of their indices j (CellOrder.idx). With
    # ``slots``, ``idx``, ``d2out`` and ``count`` are written in cell order too (row qi, not i):
    # written in UAV order, each UAV's rows landed on scattered lines (at N = 1,000,000 a miss
    # each); ``over`` stays in UAV order (the step's state.knn_truncated)
    n = spos.shape[0]
    cells = slots.shape[0] > 0
    k = idx.shape[1]
    shift, mask = np.uint64(64 - bits), (np.int64(1) << bits) - 1
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    lox, loy, loz = lo[0], lo[1], lo[2]
    for qi in prange(n):
        i = order[qi]
        w = np.int64(qi) if cells else i  # the output row
        for m in range(k):  # the row is this iteration's alone: set it here, in parallel
            idx[w, m] = -1
            d2out[w, m] = np.inf
            if cells:
                slots[qi, m] = -1
        cx, cy, cz = cell[qi, 0], cell[qi, 1], cell[qi, 2]
        px, py, pz = spos[qi, 0], spos[qi, 1], spos[qi, 2]
        rmax = math.ceil(radius[qi] / h) + 1
        seen = 0
        r = 0
        while True:
            x0, x1 = max(cx - r, 0), min(cx + r, nx - 1)
            y0, y1 = max(cy - r, 0), min(cy + r, ny - 1)
            z0, z1 = max(cz - r, 0), min(cz + r, nz - 1)
            for a in range(x0, x1 + 1):
                ea = abs(a - cx) == r
                for b in range(y0, y1 + 1):
                    eb = ea or abs(b - cy) == r
                    for c in range(z0, z1 + 1):
                        if not (eb or abs(c - cz) == r):
                            continue  # interior cell: visited in an earlier shell
                        # skip a cell that cannot hold anything nearer than what we have
                        gx = max(lox + a * h - px, px - (lox + (a + 1) * h), 0.0)
                        gy = max(loy + b * h - py, py - (loy + (b + 1) * h), 0.0)
                        gz = max(loz + c * h - pz, pz - (loz + (c + 1) * h), 0.0)
                        gap2 = gx * gx + gy * gy + gz * gz
                        if gap2 > r2[qi] or (seen > k and gap2 > d2out[w, k - 1]):
                            continue
                        key = (a * ny + b) * nz + c
                        if ends.shape[0] > 0:  # a dense box: the cell's run read directly
                            q0, q1 = (ends[key - 1] if key > 0 else 0), ends[key]
                        else:  # sparse: the occupied cells' ids looked up in the hash table
                            s = _slot(key, shift)
                            p = table[s]
                            while p >= 0 and ids[p] != key:
                                s = (s + 1) & mask
                                p = table[s]
                            if p < 0:
                                continue  # an empty cell
                            q0, q1 = starts[p], starts[p + 1]
                        for q in range(q0, q1):
                            if q == qi:
                                continue
                            if mode == 0 and sgroup[q] != sgroup[qi]:
                                continue
                            if mode == 1 and sgroup[q] == sgroup[qi]:
                                continue
                            j = order[q]
                            dx = spos[q, 0] - spos[qi, 0]
                            dy = spos[q, 1] - spos[qi, 1]
                            dz = spos[q, 2] - spos[qi, 2]
                            d2 = dx * dx + dy * dy + dz * dz
                            if d2 <= r2[qi]:
                                seen += 1
                                _insert_with(idx, d2out, w, k, j, d2, slots, qi, q)
            # anything in shell r+1 or beyond is at least r*h away
            reach = r * h
            if seen > k and d2out[w, k - 1] <= reach * reach:
                break
            if reach > radius[qi] or r >= rmax:
                break
            if x0 == 0 and y0 == 0 and z0 == 0 and x1 == nx - 1 and y1 == ny - 1 and z1 == nz - 1:
                break  # the shell already covers the whole grid
            # where the UAV sits in its cell bounds the cells left better than r*h: each cell of
            # shell r+1 or beyond is, along one axis, at least as far as that side of the block
            # visited so far. The bound is computed as the cells' gaps are, so when it exceeds
            # the radius (or the k-th distance, more than k seen) the test above would skip
            # every cell left: stopping here changes nothing but the time
            far = _side(_side(_side(np.inf, lox, px, cx, r, h, nx), loy, py, cy, r, h, ny),
                        loz, pz, cz, r, h, nz)  # fmt: skip
            if far * far > r2[qi] or (seen > k and far * far > d2out[w, k - 1]):
                break
            r += 1
        over[i] = seen > k
        c = 0
        for m in range(k):  # squared distances -> distances, and the row's count
            d2out[w, m] = math.sqrt(d2out[w, m])
            if idx[w, m] >= 0:
                c += 1
        count[w] = c


#: Fibonacci hashing (2^64 / the golden ratio) of the occupied cells' ids: the ids of neighbouring
#: cells differ by 1, nz or ny * nz and land in slots far apart
_HASH_MUL = np.uint64(0x9E3779B97F4A7C15)


@jit(inline="always")
def _slot(key, shift):
    """Home slot of cell id ``key`` in a table of ``2 ** (64 - shift)`` slots."""
    return np.int64((np.uint64(key) * _HASH_MUL) >> shift)


def _table_bits(n_ids: int) -> int:
    """log2 of the hash table's size: at least twice the occupied cells (load <= 1/2)."""
    return max(1, (2 * n_ids - 1).bit_length())


@jit
def _hash_cells(ids, bits, table):
    """Open-addressing table (linear probing) of the occupied cells: ``table[s]`` is -1 or the
    index p of a cell id ``ids[p]``; ``2 ** bits`` slots of ``table`` are used. It replaces a
    binary search of ``ids`` per visited cell (a sparse box: swarms far apart), about 10
    dependent, unpredictable steps, by one or two probes. O(occupied cells), serial."""
    size = np.int64(1) << bits
    mask = size - 1
    shift = np.uint64(64 - bits)
    table[:size] = -1
    for p in range(ids.shape[0]):
        s = _slot(ids[p], shift)
        while table[s] >= 0:
            s = (s + 1) & mask
        table[s] = p


@jit
def _finish(d2, idx, count):
    """Squared distances -> distances, and the number of valid entries per row."""
    for i in range(d2.shape[0]):
        c = 0
        for m in range(d2.shape[1]):
            d2[i, m] = math.sqrt(d2[i, m])
            if idx[i, m] >= 0:
                c += 1
        count[i] = c


@kernel(cost=1)  # six comparisons per UAV
def _bounds(pos, lo, hi):
    """Per-axis min and max of ``[N, 3]`` positions into ``lo``, ``hi`` ``[3]`` (N >= 1). A
    reduction: exact in any order, so both builds give the same bounds."""
    x0, y0, z0 = pos[0, 0], pos[0, 1], pos[0, 2]
    x1, y1, z1 = x0, y0, z0
    for i in prange(pos.shape[0]):
        x0 = min(x0, pos[i, 0])
        y0 = min(y0, pos[i, 1])
        z0 = min(z0, pos[i, 2])
        x1 = max(x1, pos[i, 0])
        y1 = max(y1, pos[i, 1])
        z1 = max(z1, pos[i, 2])
    lo[0], lo[1], lo[2] = x0, y0, z0
    hi[0], hi[1], hi[2] = x1, y1, z1


#: a counting sort over every cell of the box when it has at most this many cells per UAV (plus
#: a constant); else a merge sort of the occupied cells' keys (a sparse box: swarms far apart)
_DENSE_CELLS_PER_UAV = 4


@jit(inline="always")
def _cell_of(x, y, z, h, lo, ncell):
    """The cell ``(cx, cy, cz)`` of the point ``(x, y, z)``: cells of edge ``h`` from ``lo``,
    ``ncell`` ``[3]`` per axis (the last cell of an axis takes its upper bound)."""
    cx = min(np.int64(math.floor((x - lo[0]) / h)), ncell[0] - 1)
    cy = min(np.int64(math.floor((y - lo[1]) / h)), ncell[1] - 1)
    cz = min(np.int64(math.floor((z - lo[2]) / h)), ncell[2] - 1)
    return cx, cy, cz


@kernel(cost=2)  # three floors per UAV
def _cell_keys(pos, group, radius, h, lo, ncell, key, rec, rec_i):
    """Cell id of every UAV: cells of edge ``h`` from ``lo``, ``ncell`` ``[3]`` per axis; and,
    in the same pass in UAV order, each UAV's record for :func:`_gather`: row i of ``rec``
    ``[N, 8]`` holds the position (3) and the radius, and column 4 of ``rec_i`` (the same
    memory as int64) the group. :func:`_gather` then reads one 64-byte record per UAV by its
    index, where reading ``pos``, ``group`` and ``radius`` touched three lines, each a cache
    miss at N = 1,000,000 (benchmarks/README.md, "Packed gathers")."""
    ny, nz = ncell[1], ncell[2]
    for i in prange(pos.shape[0]):
        x, y, z = pos[i, 0], pos[i, 1], pos[i, 2]
        cx, cy, cz = _cell_of(x, y, z, h, lo, ncell)
        key[i] = (cx * ny + cy) * nz + cz
        rec[i, 0], rec[i, 1], rec[i, 2], rec[i, 3] = x, y, z, radius[i]
        rec_i[i, 4] = group[i]


@kernel(cost=2)  # one record copied per UAV
def _gather(order, rec, rec_i, h, lo, ncell, spos, sgroup, sr2, srad, scell):
    """The UAVs' rows in cell order (``order``: cell-order slot -> UAV), from their records
    (:func:`_cell_keys`), and their cells. The cells are worked out again from the positions
    (as :func:`_cell_keys` did, the same arithmetic) rather than read from the keys by UAV
    index: at N = 1,000,000 that read is one more random row per UAV, each a cache miss."""
    for q in prange(order.shape[0]):
        i = order[q]
        x, y, z, r = rec[i, 0], rec[i, 1], rec[i, 2], rec[i, 3]
        spos[q, 0], spos[q, 1], spos[q, 2] = x, y, z
        sgroup[q] = rec_i[i, 4]
        sr2[q] = r * r
        srad[q] = r
        scell[q, 0], scell[q, 1], scell[q, 2] = _cell_of(x, y, z, h, lo, ncell)


@kernel(cost=1)  # one value per UAV
def _invert(order, rank):
    """``rank`` ``[N]``: the inverse of the permutation ``order`` (``rank[order[q]] = q``)."""
    for q in prange(order.shape[0]):
        rank[order[q]] = q


@jit
def _sort_keys(key, m, order, ids, starts, counts):
    """Order of the UAVs by cell id ``key`` (stable), the occupied cells' ids and run starts;
    returns their number. ``m`` cells in all: a counting sort when ``counts`` holds ``m + 1``
    counters (then ``counts[c]`` is left at the end of cell c's run, read by the search), else a
    merge sort. Same order and runs as the NumPy ``argsort`` the set-up replaced. The one serial
    part of the set-up (about N + m steps)."""
    n = key.shape[0]
    n_ids = 0
    if m <= counts.shape[0] - 1:  # counting sort: stable, O(N + cells)
        cnt = counts[: m + 1]
        cnt[:] = 0
        for i in range(n):
            cnt[key[i] + 1] += 1
        for c in range(m):
            if cnt[c + 1] > 0:
                ids[n_ids] = c
                starts[n_ids] = cnt[c]
                n_ids += 1
            cnt[c + 1] += cnt[c]
        for i in range(n):
            p = cnt[key[i]]
            cnt[key[i]] = p + 1
            order[p] = i
    else:
        order[:] = np.argsort(key, kind="mergesort")
        prev = np.int64(-1)
        for q in range(n):
            kq = key[order[q]]
            if kq != prev:
                ids[n_ids] = kq
                starts[n_ids] = q
                n_ids += 1
                prev = kq
    starts[n_ids] = n
    return n_ids


def _sort_by_cell(pos, group, radius, h, lo, ncell, ws):
    """Bin UAVs into cells of edge ``h`` from ``lo`` and reorder them by cell id (stable): fills
    the workspace ``ws`` (:class:`_Workspace` arrays, see there) and returns the number of
    occupied cells. The keys and the reordered rows are per-UAV kernels (parallel for large
    N); the sort between them is serial."""
    key, order, spos, sgroup, sr2, srad, scell, ids, starts, counts, rec, rec_i = ws
    _cell_keys(pos, group, radius, h, lo, ncell, key, rec, rec_i)
    m = int(ncell[0]) * int(ncell[1]) * int(ncell[2])
    n_ids = _sort_keys(key, m, order, ids, starts, counts)
    _gather(order, rec, rec_i, h, lo, ncell, spos, sgroup, sr2, srad, scell)
    return n_ids


class _Workspace:
    """Scratch arrays of the compiled set-up, kept from one step to the next (per thread, per N):
    the sort key, the order, the positions, groups, squared radii, radii and cells in cell order,
    the occupied cells' ids and run starts, the counting sort's counters (in a sparse box,
    where no counting sort runs, the occupied cells' hash table: :func:`_hash_cells`), and the
    UAVs' records in UAV order (:func:`_cell_keys`, with their int64 view).

    Memory: 8 (key) + 8 (order) + 24 (positions) + 8 (group) + 16 (radii) + 24 (cells) + 8 (ids)
    + 8 (starts) + 8 x 4 (counters) + 64 (records) = 200 bytes per UAV, 200 MB at N = 1,000,000,
    held while the thread lives (one N at a time: a new N replaces it). A search in cell order
    (:func:`search_in_cells`) adds its own outputs (:meth:`cells`)."""

    _local = threading.local()

    @classmethod
    def get(cls, n: int) -> tuple:
        ws = getattr(cls._local, "ws", None)
        if ws is None or ws[0].shape[0] != n:
            ws = (
                np.empty(n, np.int64), np.empty(n, np.int64), np.empty((n, 3)),
                np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty((n, 3), np.int64),
                np.empty(n, np.int64), np.empty(n + 1, np.int64),
                np.empty(_DENSE_CELLS_PER_UAV * n + 1025, np.int64),
            )  # fmt: skip
            rec = records(n, 8)
            ws = (*ws, rec, rec.view(np.int64))
            cls._local.ws = ws
        return ws

    @classmethod
    def cells(cls, n: int, k: int, pictures: int) -> tuple:
        """``(rank [N], ((slots, idx [N, k] int32, dist [N, k], count [N] int64), ...) one per
        picture)`` for :func:`search_in_cells`, kept like :meth:`get`'s arrays: fresh pages for
        them every step cost about 10 % of the search at N = 100,000 and at 1,000,000 (page
        faults; benchmarks/README.md, "Issue 15: the rules in cell order"). The labels are int32
        (int64 from 2^31 UAVs): a row of k labels and k distances is then 16 k bytes, not 24 k,
        and the search and the rules stream these rows (benchmarks/README.md, "int32 labels in
        cell order (fourteenth session)")."""
        c = getattr(cls._local, "cells", None)
        if c is None or c[0].shape[0] != n or len(c[1]) < pictures or c[1][0][0].shape[1] != k:
            label = np.int32 if n < 2**31 else np.int64
            c = np.empty(n, np.int64), tuple(
                (np.empty((n, k), label), np.empty((n, k), label), np.empty((n, k)),
                 np.empty(n, np.int64))
                for _ in range(pictures)
            )  # fmt: skip
            cls._local.cells = c
        return c


#: a cell holds (k + 1) x this many UAVs at the swarm's mean density. With (k + 1) (the cell edge
#: about the k-NN radius) a UAV's first shell, 3^dim cells, held 9-27 times the k + 1 it needs;
#: a quarter of that took 8-46 % less time in all 12 cases measured (planar, 3-D and clustered
#: worlds of 50,000 UAVs, k = 2, 6, 12, 24), with the same neighbours; where the edge is capped
#: at the radius (the packed encounter worlds) nothing changes (benchmarks/README.md, "Issue 15:
#: the rules in cell order")
_CELL_FILL = 0.25


def _cell_size(n: int, span: np.ndarray, rmax: float, k: int) -> float:
    """Cell edge from the swarm's mean density: cells of (k + 1) x :data:`_CELL_FILL` UAVs on
    average, at most the largest radius."""
    live = span > 1e-9 * max(rmax, 1.0)
    dim = int(live.sum())
    if dim == 0:
        return max(rmax, 1.0)
    vol = float(np.prod(span[live]))
    h = (vol * (k + 1) * _CELL_FILL / n) ** (1.0 / dim)
    return float(min(max(h, rmax / 64.0, 1e-6), max(rmax, 1e-6)))


def _as(a, n: int, dtype) -> np.ndarray:
    if isinstance(a, np.ndarray) and a.shape == (n,) and a.dtype == dtype and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(np.broadcast_to(a, (n,)), dtype=dtype)


def _validate(pos, group, radius, k):
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"expected positions shaped [N, 3], got {pos.shape}")
    if k < 1:
        raise ValueError(f"expected k >= 1, got {k}")
    n = pos.shape[0]
    return pos, _as(group, n, np.int64), _as(radius, n, np.float64)


def knn(
    pos: Positions, group: Ids | int, radius: Distances | float, k: int, mode: int = SAME
) -> Neighbors:
    """k nearest neighbours of every UAV within its radius (compiled).

    Args:
        pos: ``[N, 3]`` positions [m].
        group: ``[N]`` group (swarm) id, or a scalar.
        radius: ``[N]`` search radius per UAV [m], or a scalar; a neighbour at exactly the radius counts.
        k: neighbours per UAV.
        mode: ``SAME`` (own group only), ``OTHER`` (other groups only) or ``ANY``.
    """
    pos, group, radius = _validate(pos, group, radius, k)
    n = pos.shape[0]
    if n <= _BRUTE_FORCE_MAX_N:
        idx, d, count, over = _brute(pos, group, radius, mode, k)
        return Neighbors(idx=idx, dist=d, count=count, truncated=over)
    return _grid(pos, group, radius, k, (mode,))[0][0]


def search_in_cells(
    pos: Positions,
    group: Ids,
    radius: Distances,
    k: int,
    modes: tuple[int, ...],
    rows: tuple[bool, ...] | None = None,
) -> tuple[list[Neighbors], CellOrder]:
    """The grid search's pictures, one per mode (``knn(pos, group, radius, k, mode)`` each, the
    same values), and the same pictures in its cell order (:class:`CellOrder`). For the step's
    rules at large N (``rules.cells``); N must exceed the brute-force size (96), where the grid
    search runs.

    ``rows``: per mode, whether its picture's ``idx``, ``dist`` and ``count`` are wanted in UAV
    order too (None: all). The search writes its rows in cell order; a picture's rows in UAV
    order are a scatter of those (:func:`_rows_to_uav`), skipped where not wanted: that
    picture's ``idx``, ``dist`` and ``count`` are then None (its ``truncated`` is always there).

    The cell-order arrays live in the thread's search workspace (``_Workspace``: 8 + k x 16 + 8
    bytes per UAV and picture, 208 at k = 12 with one picture) and are overwritten by the
    thread's next search of as many UAVs (the order and positions by any, the rest by the next
    :func:`search_in_cells`): use them before, or copy them. The pictures in UAV order are
    fresh arrays."""
    pos, group, radius = _validate(pos, group, radius, k)
    if pos.shape[0] <= _BRUTE_FORCE_MAX_N:
        raise ValueError(f"expected more than {_BRUTE_FORCE_MAX_N} UAVs, got {pos.shape[0]}")
    if rows is not None and len(rows) != len(modes):
        raise ValueError(f"expected one rows flag per mode ({len(modes)}), got {len(rows)}")
    pictures, cells = _grid(pos, group, radius, k, modes, cells=True, rows=rows)
    return pictures, cells


def _grid(
    pos, group, radius, k: int, modes: tuple[int, ...], cells: bool = False, rows=None
) -> tuple[list[Neighbors], CellOrder | None]:
    """The compiled search for N > the brute-force size: one set-up (bounds, cells, the sort by
    cell: compiled, into a reused workspace), then one grid pass per mode; ``cells``: the
    pictures in cell order too (else None), and in UAV order where ``rows`` (per mode; None:
    all) asks for them (see :func:`search_in_cells`)."""
    n = pos.shape[0]
    lo, hi = np.empty(3), np.empty(3)
    _bounds(pos, lo, hi)
    h = _cell_size(n, hi - lo, float(radius.max()), k)
    span_cells = np.floor((hi - lo) / h).astype(np.int64) + 1
    while float(np.prod(span_cells.astype(float))) > 2.0**62:  # keep cell ids in int64
        h *= 2.0
        span_cells = np.floor((hi - lo) / h).astype(np.int64) + 1
    ws = _Workspace.get(n)
    rank, kept = _Workspace.cells(n, k, len(modes)) if cells else (ws[1][:0], ())
    n_ids = _sort_by_cell(pos, group, radius, float(h), lo, span_cells, ws)
    _, order, spos, sgroup, sr2, srad, scell, ids, starts, counts, _, _ = ws
    m = int(np.prod(span_cells))
    # a dense box (counting sort): its counters now hold each cell's run end, read by cell id;
    # a sparse box: the counters, unused, hold the occupied cells' hash table (<= 4 N slots)
    if m <= counts.shape[0] - 1:
        ends, table, bits = counts[:m], counts[:0], 1
    else:
        bits = _table_bits(n_ids)
        ends, table = counts[:0], counts[: 1 << bits]
        _hash_cells(ids[:n_ids], bits, table)
    out = []
    for p, mode in enumerate(modes):
        # outputs are fresh, but in the workspace for the step's search in cell order (rows in
        # cell order, which the step drops within the step): the step's records keep ``over``
        # (state.knn_truncated)
        if cells:
            slots, idx, d2, count = kept[p]
        else:
            slots, idx, d2 = _NO_SLOTS, np.empty((n, k), np.int64), np.empty((n, k))
            count = np.empty(n, np.int64)
        over = np.empty(n, np.bool_)
        _grid_kernel(
            spos, sgroup, sr2, srad, mode, float(h), lo, scell, ids[:n_ids],
            starts[: n_ids + 1], ends, table, bits, order, span_cells, idx, d2, over, count,
            slots,
        )  # fmt: skip
        if cells and (rows is None or rows[p]):  # the rows in UAV order, where wanted
            idx_u, d2_u = np.empty((n, k), np.int64), np.empty((n, k))
            count_u = np.empty(n, np.int64)
            _rows_to_uav(order, idx, d2, count, idx_u, d2_u, count_u)
            out.append(Neighbors(idx=idx_u, dist=d2_u, count=count_u, truncated=over))
        elif cells:
            out.append(Neighbors(idx=None, dist=None, count=None, truncated=over))
        else:
            out.append(Neighbors(idx=idx, dist=d2, count=count, truncated=over))
    where = None
    if cells:
        where = CellOrder(
            order, tuple(kept[p][0] for p in range(len(modes))),
            tuple(kept[p][2] for p in range(len(modes))), spos, rank,
        )  # fmt: skip
    return out, where


@kernel(cost=3, width=2)  # two rows of k and a count copied per UAV
def _rows_to_uav(order, idx, dist, count, idx_u, dist_u, count_u):
    """A picture's rows from cell order to UAV order: row ``order[q]`` of ``idx_u``, ``dist_u``
    ``[N, k]`` and ``count_u`` ``[N]`` is row q of ``idx``, ``dist``, ``count`` (the entries
    are UAV indices in both)."""
    k = idx.shape[1]
    for q in prange(order.shape[0]):
        i = order[q]
        for m in range(k):
            idx_u[i, m] = idx[q, m]
            dist_u[i, m] = dist[q, m]
        count_u[i] = count[q]


#: the grid kernel's ``slots`` when no cell-order picture is wanted
_NO_SLOTS = np.empty((0, 1), np.int64)


def mates_and_threats(
    pos: Positions, group: Ids, radius: Distances | float, k: int
) -> tuple[Neighbors, Neighbors]:
    """``(knn(..., SAME), knn(..., OTHER))`` with one validation, and for small N one scan: the
    simulator needs both pictures every step when there is more than one group."""
    pos, group, radius = _validate(pos, group, radius, k)
    if pos.shape[0] <= _BRUTE_FORCE_MAX_N:
        i_s, d_s, c_s, t_s, i_o, d_o, c_o, t_o = _brute_both(pos, group, radius, k)
        return Neighbors(i_s, d_s, c_s, t_s), Neighbors(i_o, d_o, c_o, t_o)
    same, other = _grid(pos, group, radius, k, (SAME, OTHER))[0]  # one set-up for both
    return same, other


def mates_and_threats_reference(pos, group, radius, k: int) -> tuple[Neighbors, Neighbors]:
    """Oracle of :func:`mates_and_threats`: two :func:`knn_reference` calls."""
    return knn_reference(pos, group, radius, k, SAME), knn_reference(pos, group, radius, k, OTHER)


def knn_reference(
    pos: Positions, group: Ids | int, radius: Distances | float, k: int, mode: int = SAME
) -> Neighbors:
    """SciPy ``cKDTree`` oracle of :func:`knn`: one tree per group (or per complement of a group)."""
    pos, group, radius = _validate(pos, group, radius, k)
    n = pos.shape[0]
    idx = np.full((n, k), -1, dtype=np.int64)
    dist = np.full((n, k), np.inf)
    over = np.zeros(n, dtype=bool)
    groups = [None] if mode == ANY else np.unique(group)
    for g in groups:
        if g is None:
            members, pool = np.arange(n), np.arange(n)
        elif mode == SAME:
            members = pool = np.flatnonzero(group == g)
        else:
            members, pool = np.flatnonzero(group == g), np.flatnonzero(group != g)
        if members.size == 0 or pool.size == 0:
            continue
        # k for the neighbours, +1 for oneself, +1 sentinel that reveals a tie cut at the last slot
        kk = min(k + 2, pool.size)
        tree = cKDTree(pos[pool])
        d, j = tree.query(
            pos[members], k=kk, distance_upper_bound=float(radius[members].max()) * (1 + 1e-12)
        )
        d, j = d.reshape(members.size, kk), j.reshape(members.size, kk)
        if kk > 1:
            # the tree cuts a tie at the last slot arbitrarily: widen those rows to the whole tie
            # (the ball a hair wider than the tie: at exactly its distance, the ball's own
            # rounding of r^2 could leave the tied UAVs out, and the row then held oneself only)
            for row in np.flatnonzero(np.isfinite(d[:, -1]) & (d[:, -1] == d[:, -2])):
                cand = np.asarray(
                    tree.query_ball_point(pos[members[row]], d[row, -1] * (1 + 1e-12)),
                    dtype=np.int64,
                )
                dc = np.linalg.norm(pos[pool[cand]] - pos[members[row]], axis=1)
                best = np.lexsort((pool[cand], dc))[:kk]
                d[row], j[row] = dc[best], cand[best]
        ok = np.isfinite(d)
        jj = np.where(ok, pool[np.minimum(j, pool.size - 1)], -1)
        ok &= (jj != members[:, None]) & (d <= radius[members][:, None])
        # order each row by (distance, index), the documented tie rule (the tree's order is arbitrary)
        d = np.where(ok, d, np.inf)
        jj = np.where(ok, jj, np.iinfo(np.int64).max)
        order = np.lexsort((jj, d), axis=1)
        d, jj, ok = (np.take_along_axis(a, order, axis=1) for a in (d, jj, ok))
        # the k + 2 nearest hold oneself, k kept and at least one more if there are more than k
        over[members] = ok.sum(axis=1) > k
        rank = np.cumsum(ok, axis=1) - 1
        rows, cols = np.nonzero(ok & (rank < k))
        idx[members[rows], rank[rows, cols]] = jj[rows, cols]
        dist[members[rows], rank[rows, cols]] = d[rows, cols]
    return Neighbors(idx=idx, dist=dist, count=(idx >= 0).sum(axis=1), truncated=over)


@jit(inline="always")
def _merge_row(pos, pic, i, r2, idx, d2out):
    """Row i of the sorted picture ``pic`` into the top-k ``idx`` / ``d2out``, within ``r2``."""
    k = idx.shape[1]
    for m in range(min(pic.shape[1], k)):  # entries past the k-th lose to the first k
        j = pic[i, m]
        if j < 0:
            break
        # the grid kernel's and the scan's squared distance, term for term
        dx = pos[j, 0] - pos[i, 0]
        dy = pos[j, 1] - pos[i, 1]
        dz = pos[j, 2] - pos[i, 2]
        d2 = dx * dx + dy * dy + dz * dz
        if d2 > r2:
            break  # the row is sorted: the rest are farther
        _insert(idx, d2out, i, k, j, d2)


@kernel(cost=2)  # the first few entries of two rows
def _narrow(pos, idx_a, idx_b, r2, idx, d2out, count):
    """:func:`narrowed`'s search: the rows of ``idx_a`` then ``idx_b`` (``[N, ka]``, ``[N, kb]``,
    sorted by distance, -1 padding) merged into ``idx`` / ``d2out`` ``[N, k]`` within ``r2``."""
    n, k = pos.shape[0], idx.shape[1]
    for i in prange(n):
        for m in range(k):  # the row is this iteration's alone: set it here, in parallel
            idx[i, m] = -1
            d2out[i, m] = np.inf
        _merge_row(pos, idx_a, i, r2[i], idx, d2out)
        _merge_row(pos, idx_b, i, r2[i], idx, d2out)
        c = 0
        for m in range(k):
            d2out[i, m] = math.sqrt(d2out[i, m])
            if idx[i, m] >= 0:
                c += 1
        count[i] = c


def narrowed(
    pos: Positions, pictures: tuple[Neighbors, ...], radius: Distances | float, k: int
) -> Neighbors:
    """The k nearest within ``radius`` of the UAVs held in one or two wider pictures: from
    ``mates_and_threats(pos, group, R, K)``'s pair it is ``knn(pos, group, radius, k, ANY)``, and
    from one picture of a mode that mode's ``knn(pos, group, radius, k, mode)``, identical in
    ``idx``, ``dist`` and ``count`` (the same squared distances, the same tie rule) wherever
    ``radius <= R`` and ``k <= K``: the rows are sorted, so the candidates within the smaller
    radius are a prefix of each row. A caller that already has the wide pictures (the step's)
    then skips a search. ``truncated`` is None: the pictures cannot tell it.

    Args:
        pos: ``[N, 3]`` positions [m], the ones the pictures were searched at.
        pictures: one or two :class:`Neighbors` of the same N (disjoint candidates: a UAV in
            both would be counted twice).
        radius: ``[N]`` or scalar [m]; k: neighbours per UAV.
    """
    pos, _, radius = _validate(pos, 0, radius, k)
    if not 1 <= len(pictures) <= 2:
        raise ValueError(f"expected one or two pictures, got {len(pictures)}")
    n = pos.shape[0]
    a = pictures[0].idx
    b = pictures[1].idx if len(pictures) == 2 else np.empty((n, 0), np.int64)
    idx, d2 = np.empty((n, k), np.int64), np.empty((n, k))
    count = np.empty(n, np.int64)
    _narrow(pos, a, b, radius * radius, idx, d2, count)
    return Neighbors(idx=idx, dist=d2, count=count)


def narrowed_reference(pos, pictures, radius, k: int) -> Neighbors:
    """NumPy oracle of :func:`narrowed`: every entry of the pictures, kept within the radius and
    ordered by (squared distance, index)."""
    pos, _, radius = _validate(pos, 0, radius, k)
    cand = np.concatenate([p.idx for p in pictures], axis=1)
    ok = cand >= 0
    j = np.where(ok, cand, 0)
    diff = pos[j] - pos[:, None, :]
    d2 = diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1] + diff[..., 2] * diff[..., 2]
    ok &= d2 <= (radius * radius)[:, None]
    d2 = np.where(ok, d2, np.inf)
    key = np.where(ok, cand, np.iinfo(np.int64).max)
    order = np.lexsort((key, d2), axis=1)[:, :k]
    d2, key, ok = (np.take_along_axis(x, order, axis=1) for x in (d2, key, ok))
    idx = np.where(ok, key, -1)
    pad = max(0, k - idx.shape[1])
    idx = np.pad(idx, ((0, 0), (0, pad)), constant_values=-1)
    dist = np.pad(np.sqrt(d2), ((0, 0), (0, pad)), constant_values=np.inf)
    return Neighbors(idx=idx, dist=dist, count=(idx >= 0).sum(axis=1))
