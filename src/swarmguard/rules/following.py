"""Following: fly toward two members, the nearest one and one drawn at random (seed eqs 14–17).

The seed gives a desired angle pair for each of the two members; this implementation steers along the
sum of the two unit line-of-sight vectors, i.e. the bisector of the two lines of sight, so the rule stays
one desired direction with one weight. With only one of the two available (no member sensed, or a
swarm of two) it steers toward that one. The random member is ``Sense.partner``, redrawn by the simulator
every ``follow_redraw`` seconds from the run's seed.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit, kernel, prange
from .base import EPS, Rule, RuleOutput, Sense, angles_of, output_from_directions

__all__ = ["FOLLOWING", "draw_partners"]


@jit(inline="always")
def _toward(ex, ey, ez, dx, dy, dz):
    """``(dx, dy, dz)`` plus the unit vector along ``(ex, ey, ez)`` (unchanged when shorter
    than EPS)."""
    r = math.sqrt(ex * ex + ey * ey + ez * ez)
    if r > EPS:
        return dx + ex / r, dy + ey / r, dz + ez / r
    return dx, dy, dz


@jit(inline="always")
def _write(i, psi, gamma, dx, dy, dz, out_psi, out_gamma, out_active):
    """Row i of the outputs: the direction ``(dx, dy, dz)``'s angles, or inactive (own angles)."""
    out_psi[i], out_gamma[i], out_active[i] = psi[i], gamma[i], False
    if dx * dx + dy * dy + dz * dz > EPS * EPS:
        out_psi[i], out_gamma[i] = angles_of(dx, dy, dz)
        out_active[i] = True


@kernel(cost=4, width=3)  # the partner, and each of k neighbours
def _kernel(pos, psi, gamma, nbr, partner, out_psi, out_gamma, out_active):
    for i in prange(pos.shape[0]):
        dx = dy = dz = 0.0
        for j in (nbr[i, 0], partner[i]):
            if j < 0 or j == i:
                continue
            ex, ey, ez = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2]
            dx, dy, dz = _toward(ex, ey, ez, dx, dy, dz)
        _write(i, psi, gamma, dx, dy, dz, out_psi, out_gamma, out_active)


@kernel(cost=4)  # the nearest mate and the partner
def _kernel_gathered(pos, psi, gamma, nbr, partner_pos, partner_ok, out_psi, out_gamma, out_active):
    """:func:`_kernel` with the partner's position given per row (``partner_pos`` ``[N, 3]``,
    read where ``partner_ok`` ``[N]`` bool: a partner that is not oneself) instead of read at
    its index: the large-N step in cell order (``rules.cells``) gathers it along with the
    other inputs, so the one read of a random UAV's row is not paid twice (once for its slot,
    once for its position). The same arithmetic in the same order: the same bits."""
    for i in prange(pos.shape[0]):
        dx = dy = dz = 0.0
        j = nbr[i, 0]
        if j >= 0 and j != i:
            ex, ey, ez = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2]
            dx, dy, dz = _toward(ex, ey, ez, dx, dy, dz)
        if partner_ok[i]:
            ex = partner_pos[i, 0] - pos[i, 0]
            ey = partner_pos[i, 1] - pos[i, 1]
            ez = partner_pos[i, 2] - pos[i, 2]
            dx, dy, dz = _toward(ex, ey, ez, dx, dy, dz)
        _write(i, psi, gamma, dx, dy, dz, out_psi, out_gamma, out_active)


def following(s: Sense, out: RuleOutput | None = None) -> RuleOutput:
    out = RuleOutput.empty(s.pos.shape[0]) if out is None else out
    _kernel(s.pos, s.psi, s.gamma, s.mates.idx, s.partner, out.psi, out.gamma, out.active)
    return out


def following_reference(s: Sense) -> RuleOutput:
    n = s.pos.shape[0]
    total = np.zeros((n, 3))
    for j in (s.mates.idx[:, 0], s.partner):
        ok = (j >= 0) & (j != np.arange(n))
        e = s.pos[np.maximum(j, 0)] - s.pos
        r = np.linalg.norm(e, axis=1)
        ok &= r > EPS
        total += np.where(ok[:, None], e / np.where(ok, r, 1.0)[:, None], 0.0)
    return output_from_directions(total, np.ones(n, dtype=bool), s.psi, s.gamma)


FOLLOWING = Rule("following", following, following_reference, "seed eqs (14)-(17)")


def draw_partners(swarm: np.ndarray, seed: int, draw: int) -> np.ndarray:
    """For each UAV, a member of its own swarm drawn uniformly among the others (-1 if alone).

    Deterministic in ``(seed, draw)``; vectorised (no loop over UAVs).
    """
    n = swarm.shape[0]
    if n == 0:
        return np.empty(0, dtype=np.int64)
    rng = np.random.default_rng([int(seed), 0x5EED, int(draw)])
    order = np.argsort(swarm, kind="stable")
    counts = np.bincount(swarm)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n) - starts[swarm[order]]
    cnt = counts[swarm]
    pick = np.floor(rng.random(n) * np.maximum(cnt - 1, 1)).astype(np.int64)
    pick += pick >= rank  # skip oneself
    partner = order[np.minimum(starts[swarm] + pick, n - 1)]
    return np.where(cnt > 1, partner, -1).astype(np.int64)
