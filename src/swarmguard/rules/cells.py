"""The six rules of :data:`RULES` and the blend on the UAVs in the search's cell order, for large
swarms (issue 15).

A rule kernel reads each neighbour's position, flight direction and speed by the neighbour's
index. The indices of a swarm's members say nothing of where they fly, so at N = 100,000 the
neighbours of one UAV lie tens of thousands of rows apart (median |j − i| = 29,000 in
benchmarks/step.py's workload), and from a few hundred thousand UAVs on nearly every such read
misses the caches. The grid search sorts the UAVs by cell anyway (``neighbors.CellOrder``): in
that order the members of one neighbourhood sit in a few runs of nearby rows. So the step
gathers every array the rules and the blend read into cell order (:func:`_to_cells`, one pass),
runs the very rule and blend kernels of the multi-call path on them, with the neighbour tables
the search wrote in cell-order slots, and scatters the two deviations back to UAV order
(:func:`_from_cells`). Each UAV's computation is the same arithmetic on the same values, in the
same neighbour order, so the deviations are the multi-call path's bit for bit; the one place
where the order of the UAVs matters, the overall mechanism's choice among equally large heading
changes (``evasion._share``), visits the rows in UAV order (tests/test_cells.py).
"""

from __future__ import annotations

import threading

import numpy as np

from .._jit import kernel, prange
from ..arrays import records
from ..kinematics import _unit_velocity_kernel
from ..neighbors import CellOrder, Neighbors
from . import alliance, cohesion, dispersion, evasion, following, homing
from .blend import _kernel as _blend_kernel
from .blend import holding
from .fused import _EVADING, ORDER

__all__ = ["rules_and_blend_cells"]


@kernel(cost=2)  # a row of a few values copied per UAV, in order
def _pack(psi, gamma, speed, partner, target, dmin, rc, weights, held, rec, rec_i):
    """The rules' per-UAV inputs side by side in one record per UAV, in UAV order (a pass that
    reads and writes in order): row i of ``rec`` ``[N, W]`` holds psi, gamma, speed, the target
    (3), the interval, the collision radius, the R weights and held (1.0 or 0.0); its last
    column, read through ``rec_i`` (the same memory as int64), the partner. :func:`_to_cells`
    then reads one record per UAV, a cache line or two, where reading the inputs themselves by
    UAV index touched one line per array: at N = 1,000,000 each a miss (benchmarks/README.md,
    "Packed gathers")."""
    n_rules = weights.shape[1]
    last = rec.shape[1] - 1
    for i in prange(psi.shape[0]):
        rec[i, 0] = psi[i]
        rec[i, 1] = gamma[i]
        rec[i, 2] = speed[i]
        for a in range(3):
            rec[i, 3 + a] = target[i, a]
        rec[i, 6] = dmin[i]
        rec[i, 7] = rc[i]
        for r in range(n_rules):
            rec[i, 8 + r] = weights[i, r]
        rec[i, 8 + n_rules] = 1.0 if held[i] else 0.0
        rec_i[i, last] = partner[i]


@kernel(cost=6)  # a record and the partner's position gathered from scattered places per UAV
def _to_cells(
    order, pos, rec, rec_i, c_ppos, c_pok, c_psi, c_gamma, c_speed, c_target, c_dmin, c_rc,
    c_weights, c_held,
):  # fmt: skip
    """The rules' per-UAV inputs in cell order: row q of each ``c_*`` is the value of UAV
    ``order[q]`` in its record (:func:`_pack`); for the partner (a UAV index), its position
    (``c_ppos`` ``[N, 3]``, from ``pos``) and whether there is one that is not oneself
    (``c_pok``): following's one read of a random UAV, done here once instead of as its slot
    here (``rank[p]``, a random row) and its position in the rule (another). The positions
    themselves are the search's (``CellOrder.pos``, already in cell order)."""
    n_rules = c_weights.shape[1]
    last = rec.shape[1] - 1
    for q in prange(order.shape[0]):
        i = order[q]
        c_psi[q] = rec[i, 0]
        c_gamma[q] = rec[i, 1]
        c_speed[q] = rec[i, 2]
        for a in range(3):
            c_target[q, a] = rec[i, 3 + a]
        c_dmin[q] = rec[i, 6]
        c_rc[q] = rec[i, 7]
        for r in range(n_rules):
            c_weights[q, r] = rec[i, 8 + r]
        c_held[q] = rec[i, 8 + n_rules] != 0.0
        p = rec_i[i, last]
        ok = p >= 0 and p != i
        c_pok[q] = ok
        if ok:
            c_ppos[q, 0], c_ppos[q, 1], c_ppos[q, 2] = pos[p, 0], pos[p, 1], pos[p, 2]


@kernel(cost=4)  # four values per UAV
def _evasion_to_cells(order, swarm, common, d_e, gmax, c_swarm, c_common, c_de, c_gmax):
    """The evasion rule's own inputs in cell order (as :func:`_to_cells`; the threats'
    distances the search wrote in cell order already, ``CellOrder.dist``)."""
    for q in prange(order.shape[0]):
        i = order[q]
        c_swarm[q] = swarm[i]
        c_common[q] = common[i]
        c_de[q] = d_e[i]
        c_gmax[q] = gmax[i]


@kernel(cost=1)  # two values per UAV
def _from_cells(order, c_dpsi, c_dgamma, dpsi, dgamma):
    """The deviations back in UAV order: row ``order[q]`` of ``dpsi``, ``dgamma`` is row q of
    ``c_dpsi``, ``c_dgamma`` (``order`` a permutation: each row written once)."""
    for q in prange(order.shape[0]):
        i = order[q]
        dpsi[i] = c_dpsi[q]
        dgamma[i] = c_dgamma[q]


_BUFFERS = threading.local()


def _buffers(n: int, r: int) -> tuple:
    """The cell-order arrays of :func:`rules_and_blend_cells`, kept from step to step per
    thread (fresh pages for them would cost page faults every step at a million UAVs; nothing
    the step returns refers to them): the partners' positions, flight directions, targets
    ``[N, 3]``; angles, speed ``[N]``; whether there is a partner ``[N]`` bool; intervals
    ``[N]``; weights ``[N, R]``; collision radii ``[N]``; held ``[N]``; the two deviations
    ``[N]``; and :func:`_pack`'s records ``[N, W]`` (W = 10 + R rounded up to 8: whole 64-byte
    lines, each record starting on a line) with their int64 view. 306 bytes per UAV at R = 6
    (the positions are the search's)."""
    b = getattr(_BUFFERS, "b", None)
    if b is None or b[0].shape[0] != n or b[8].shape[1] != r:
        rec = records(n, -(-(10 + r) // 8) * 8)
        b = _BUFFERS.b = (
            np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty(n), np.empty(n),
            np.empty(n), np.empty(n, np.bool_), np.empty(n), np.empty((n, r)), np.empty(n),
            np.empty(n, np.bool_), np.empty(n), np.empty(n), rec, rec.view(np.int64),
        )  # fmt: skip
    return b


def rules_and_blend_cells(
    cells: CellOrder, threats: Neighbors, pos, speed, psi, gamma, swarm, partner, target,
    min_interval, collision_radius, evasion_distance, gamma_max, common, silent, weights, rows,
    held=None,
):  # fmt: skip
    """The blend's ``(dpsi, dgamma)`` (``[N]`` [rad], UAV order) of the default rule table,
    computed on the UAVs in cell order: the same values as ``fused.rules_and_blend`` and the
    multi-call step, bit for bit.

    Args:
        cells: the step's search in cell order (``neighbors.search_in_cells``): the mates'
            picture first, then the threats' if there are two.
        threats: the threats' picture (UAV order): the second of ``cells``, or, with one
            picture in ``cells``, a picture with no entries at all (one swarm: every row is the
            same in any order).
        pos .. weights: the step's ``Sense`` fields, in UAV order (as ``rules_and_blend``);
            ``silent`` the ``[6]`` bool rules to skip, or None. ``pos`` must be the positions
            searched: the rules read them in cell order from ``cells.pos``, and ``pos`` only
            for the partners'.
        rows: the four ``[6, N]`` rule rows to write (gain filled with 1); they are left in cell
            order.
        held: ``[N]`` bool, the UAVs that hold on their last waypoint, or None.
    """
    n = psi.shape[0]
    order = cells.order  # (its inverse, cells.rank, only where the overall mechanism shares)
    if order.shape[0] != n or cells.pos.shape[0] != n:
        raise ValueError(f"expected a cell order of {n} UAVs, got {order.shape[0]}")
    mates = cells.idx[0]
    if len(cells.idx) > 1:  # the threats' rows, already in cell order
        tidx, tdist = cells.idx[1], cells.dist[1]
    elif threats.count.any():
        raise ValueError("a threat picture with entries needs its cell order (a second picture)")
    else:  # no entry anywhere: every row is the same in any order
        tidx, tdist = threats.idx, threats.dist
    if silent is None:
        silent = np.zeros(len(ORDER), np.bool_)
    psi_k, gamma_k, active_k, gain_k = rows
    c_ppos, c_vel, c_target, c_psi, c_gamma, c_speed, c_pok, c_dmin, c_weights, c_rc, c_held, \
        c_dpsi, c_dgamma, rec, rec_i = _buffers(n, weights.shape[1])  # fmt: skip
    c_pos = cells.pos
    _pack(
        psi, gamma, speed, partner, target, min_interval, collision_radius, weights,
        holding(held, n), rec, rec_i,
    )  # fmt: skip
    _to_cells(
        order, pos, rec, rec_i, c_ppos, c_pok, c_psi, c_gamma, c_speed, c_target, c_dmin, c_rc,
        c_weights, c_held,
    )  # fmt: skip
    _unit_velocity_kernel(c_psi, c_gamma, c_vel)
    for r, name in enumerate(ORDER):
        if silent[r]:  # weight 0 everywhere: as the multi-call step writes the row
            psi_k[r], gamma_k[r], active_k[r] = c_psi, c_gamma, False
            continue
        out = (psi_k[r], gamma_k[r], active_k[r])
        if name == "cohesion":
            cohesion._kernel(c_pos, c_psi, c_gamma, mates, *out)
        elif name == "following":
            following._kernel_gathered(c_pos, c_psi, c_gamma, mates, c_ppos, c_pok, *out)
        elif name == "homing":
            homing._kernel(c_pos, c_psi, c_gamma, c_target, *out)
        elif name == "dispersion":
            dispersion._kernel(
                c_pos, c_vel, c_speed, c_psi, c_gamma, mates, c_dmin, c_rc, *out, gain_k[r]
            )
        elif name == "alliance":
            alliance._kernel(c_vel, c_psi, c_gamma, mates, *out)
        else:  # evasion, with its own inputs reordered only when it runs
            c_swarm, c_common = np.empty(n, np.int64), np.empty(n, np.bool_)
            c_de, c_gmax = np.empty(n), np.empty(n)
            _evasion_to_cells(
                order, swarm, common, evasion_distance, gamma_max, c_swarm, c_common, c_de,
                c_gmax,
            )  # fmt: skip
            worst = np.empty((n, 2 * evasion._N_CAND + 1))
            evasion._kernel(
                c_pos, c_psi, c_gamma, c_speed, c_vel, c_target, c_common, tidx, tdist, c_de,
                c_rc, c_gmax, worst, *out, gain_k[r],
            )  # fmt: skip
            if c_common.any():  # the first of equal heading changes in UAV order: rows by rank
                n_swarms = int(c_swarm.max()) + 1
                evasion._share(
                    c_swarm, c_psi, c_common, psi_k[r], active_k[r], gain_k[r], n_swarms,
                    cells.rank,
                )  # fmt: skip
    _blend_kernel(
        c_psi, c_gamma, psi_k, gamma_k, active_k, gain_k, c_weights, c_held, _EVADING, c_dpsi,
        c_dgamma,
    )  # fmt: skip
    dpsi, dgamma = np.empty(n), np.empty(n)
    _from_cells(order, c_dpsi, c_dgamma, dpsi, dgamma)
    return dpsi, dgamma
