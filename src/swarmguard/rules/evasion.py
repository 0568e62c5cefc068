"""Evasion: the sixth rule, turning away from collision threats (seed eqs 28–32).

In the seed, the evasive angles are the current ones plus transformation functions of where the
threats lie relative to the UAV: one in the horizontal plane (eqs 28–29) and one in the vertical plane
(eqs 30–31). Their form was lost. We read "where the threat lies" as its position *and* its motion
relative to the UAV, because a threat's bearing alone cannot tell a threat that will pass from one
that will hit.

**Horizontal transformation** (eqs 28–29). For a candidate heading ψ_c, each threat j (position
p_j, velocity v_j) is checked against straight flight at ψ_c, over a horizon T_h:

    r = p_j - p_i,   w = v_j - V u(ψ_c),   t* = -(r·w)/|w|^2,   miss = |r + w t*|

The pair is in conflict when 0 < t* < T_h and miss < R_s. Candidates are the current heading and
steps of 5° both ways. Which conflict-free candidate is flown depends on the nearest conflicting
threat:

- **Opposing traffic** (the threat's velocity has a negative component along the UAV's): the seed's
  choice, the conflict-free candidate closest to the current heading. Ties go to the right turn,
  so two UAVs meeting head-on both turn right, as the rules of the air say.
- **Traffic the same way** (a positive component), for a UAV deciding alone (not in the overall
  mechanism's common picture, which turns the swarm as one body by the seed's order): the
  conflict-free candidate that makes the
  smallest total turn from the current heading ψ through ψ_e to the preferred heading ψ_p, the
  heading to the UAV's homing target (its route), counted in candidate steps:
  ``cost(ψ_c) = |ψ_c - ψ| + |ψ_c - ψ_p|``. Ties go to the one nearer ψ_p, then to the right
  turn. Every candidate between ψ and ψ_p costs the same, so of those the UAV takes the one
  nearest its route; on its route (ψ = ψ_p) this is the seed's choice again. With no target,
  ψ_p = ψ.

Both prefer a candidate whose guard band is conflict-free too. If every candidate is in conflict,
ψ_e is the one with the largest smallest miss distance (nearest ψ first, right first).

Why the route for traffic the same way (issue 11): a member pushed into another swarm's stream
flies parallel to it. Each turn back toward its route is in conflict with the stream, and the free
heading nearest the current one is the stream's again. Traced in generated encounters, such
members flew 80 s in the other swarm's stream and ended 1.6 km from their own. This is the
preferred-velocity choice of velocity-obstacle methods, kept to the seed's heading candidates.
Why not in the overall mechanism's common picture: the swarm flies its members' largest heading
change, and a member's turn toward its own route became the whole swarm's (the `turns` family
without the filter, 50 encounters: 5 colliding against 0 with the seed's order there).
Why not for opposing traffic: with the route preference there, two members meeting nearly head-on
each turned toward its own route, to the same side of the world, and collided (traced in a
5-swarm converging encounter); the right-turn order keeps head-on resolutions reciprocal.

**Vertical transformation** (eqs 30–31): ``γ_e = -γ_max sin(ε)``, with ε the elevation of the
nearest conflicting threat. The UAV climbs from a threat below and dives from one above.

**Activity and weight** (eq. 32). The rule is active when the current heading is in conflict with a
threat inside the evasion distance D_e. Its weight is zero at and beyond D_e and grows without bound
as the nearest conflicting threat closes to the collision radius R_c:

    gain = (D_e - d) / (d - R_c)   for R_c < d < D_e,   GAIN_MAX for d <= R_c

When no candidate heading is conflict-free, the gain is floored at 1: the conflict cannot be
resolved by a turn within reach, so it is evaded at full weight however far the threat still is.
The scenario's evasion weight multiplies this gain.

**Common picture** (overall mechanism, §3.1). For the UAVs flagged ``Sense.common``, the largest
heading change (ψ_e − ψ) any member of the swarm needs is flown, with gain 1, by every member that
has no conflict of its own, so the swarm turns as one body. A member in conflict keeps its own
evasive heading and gain. Sharing the gain as well would let evasion override dispersion inside the
swarm; sharing the heading with a member in conflict can turn it into its own threat.

Constants: R_s = ``MISS_FACTOR`` × R_c, T_h = ``HORIZON`` s.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit, kernel, prange
from ..kinematics import _wrap, wrap_angle
from .base import Rule, RuleOutput, Sense

__all__ = ["EVASION", "GAIN_MAX", "GUARD", "HORIZON", "MISS_FACTOR", "STEP"]

#: gain once the threat is inside the collision radius
GAIN_MAX = 1e6
#: required miss distance, in collision radii
MISS_FACTOR = 4.0
#: look-ahead horizon of the conflict check [s]
HORIZON = 20.0
#: candidate heading step [rad], and how many candidates each way (up to 180 degrees)
STEP = math.radians(5.0)
_N_CAND = 36
#: guard band [candidate steps] each side of a heading: evasion stays on while a heading within
#: GUARD steps of the current one is in conflict, and flies a heading whose band is clear
GUARD = 1


@jit(inline="always")
def _closest(rx, ry, rz, wx, wy, wz):
    """Closest approach within the horizon of a straight relative motion r + w t: its distance
    over t in [0, HORIZON], and whether the pair is closing now (r·w < 0)."""
    rw = rx * wx + ry * wy + rz * wz
    if rw >= 0.0:
        return math.sqrt(rx * rx + ry * ry + rz * rz), False
    w2 = wx * wx + wy * wy + wz * wz
    t = min(-rw / w2, HORIZON)
    mx, my, mz = rx + wx * t, ry + wy * t, rz + wz * t
    return math.sqrt(mx * mx + my * my + mz * mz), True


@jit(inline="always")
def _pair_miss(pos, speed, vel, i, j, ux, uy, uz):
    """:func:`_closest` of threat j for UAV i flying the unit direction u, and r = p_j − p_i."""
    rx, ry, rz = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2]
    wx = speed[j] * vel[j, 0] - speed[i] * ux
    wy = speed[j] * vel[j, 1] - speed[i] * uy
    wz = speed[j] * vel[j, 2] - speed[i] * uz
    miss, closing = _closest(rx, ry, rz, wx, wy, wz)
    return miss, closing, rx, ry, rz


@kernel(cost=4, width=7)  # each of k threats (candidates only for the threatened)
def _kernel(
    pos, psi, gamma, speed, vel, target, common, tidx, tdist, d_e, rc, gmax, worst, out_psi,
    out_gamma, out_active, out_gain,
):  # fmt: skip
    # worst [N, 2 _N_CAND + 1]: scratch, the smallest miss of each candidate (inf: conflict-free),
    # candidates by deviation index d = -_N_CAND .. _N_CAND at column d + _N_CAND
    k = tidx.shape[1]
    n_c = 2 * _N_CAND + 1
    for i in prange(pos.shape[0]):
        out_psi[i], out_gamma[i], out_active[i], out_gain[i] = psi[i], gamma[i], False, 1.0
        if tidx[i, 0] < 0 or tdist[i, 0] >= d_e[i]:
            continue
        rs = MISS_FACTOR * rc[i]
        cg = math.cos(gamma[i])
        near_d, near_elev, near_j = math.inf, 0.0, -1
        for col in range(n_c):
            pc = psi[i] + (col - _N_CAND) * STEP
            ux, uy, uz = cg * math.cos(pc), cg * math.sin(pc), math.sin(gamma[i])
            w_min = math.inf
            for q in range(k):
                j = tidx[i, q]
                if j < 0 or tdist[i, q] >= d_e[i]:
                    break  # rows are sorted by distance
                miss, closing, rx, ry, rz = _pair_miss(pos, speed, vel, i, j, ux, uy, uz)
                if closing and miss < rs:
                    w_min = min(w_min, miss)
                    if col == _N_CAND and tdist[i, q] < near_d:
                        near_d, near_j = tdist[i, q], j
                        near_elev = math.atan2(rz, math.hypot(rx, ry))
            worst[i, col] = w_min
        # the nearest threat in conflict with a heading of the guard band around the current one
        if near_d == math.inf:
            for g in range(1, GUARD + 1):
                for col in (_N_CAND - g, _N_CAND + g):
                    if worst[i, col] < math.inf:
                        near_d, near_elev, near_j = _nearest_conflict(
                            pos, psi[i] + (col - _N_CAND) * STEP, gamma[i], speed, vel, tidx,
                            tdist, d_e[i], rs, i,
                        )  # fmt: skip
                        break
                if near_d < math.inf:
                    break
        if near_d == math.inf:
            continue  # every heading of the guard band is conflict-free: nothing to evade
        # the clear candidate (itself and its guard band conflict-free) of least key, else the
        # conflict-free one of least key (_route_key), else the one with the largest smallest
        # miss, in order of |deviation| (0, -step, +step, ...: right turn first)
        o = 0  # opposing traffic: the seed's order (the free heading nearest ψ, right first)
        same_way = vel[i, 0] * vel[near_j, 0] + vel[i, 1] * vel[near_j, 1]
        if not common[i] and same_way + vel[i, 2] * vel[near_j, 2] > 0:
            o = _preferred_steps(pos, psi, target, i)  # traffic the same way: toward the route
        best_clear, best_free = -_N_CAND - 1, -_N_CAND - 1
        key_clear, key_free = 1 << 30, 1 << 30
        best_psi, best_miss = psi[i], -1.0
        for m in range(n_c):
            half = (m + 1) // 2
            d = 0 if m == 0 else (-half if m % 2 == 1 else half)
            col = d + _N_CAND
            if worst[i, col] == math.inf:
                key = _route_key(d, o)
                ok = True
                for g in range(-GUARD, GUARD + 1):
                    c2 = col + g
                    if 0 <= c2 < n_c and worst[i, c2] < math.inf:
                        ok = False
                if ok and key < key_clear:
                    best_clear, key_clear = d, key
                if key < key_free:
                    best_free, key_free = d, key
            elif worst[i, col] > best_miss:
                best_psi, best_miss = psi[i] + d * STEP, worst[i, col]
        found = best_free >= -_N_CAND
        if best_clear >= -_N_CAND:
            best_psi = psi[i] + best_clear * STEP
        elif found:
            best_psi = psi[i] + best_free * STEP
        out_psi[i] = _wrap(best_psi)
        out_gamma[i] = -gmax[i] * math.sin(near_elev)
        out_active[i] = True
        gap = near_d - rc[i]
        span = d_e[i] - near_d
        out_gain[i] = GAIN_MAX if gap * GAIN_MAX <= span else span / gap
        if not found:
            out_gain[i] = max(out_gain[i], 1.0)


@jit(inline="always")
def _preferred_steps(pos, psi, target, i):
    """ψ_p − ψ in candidate steps, rounded (0 without a target)."""
    dx, dy = target[i, 0] - pos[i, 0], target[i, 1] - pos[i, 1]
    if not dx * dx + dy * dy > 1e-18:  # NaN (no target) fails too
        return 0
    return round(_wrap(math.atan2(dy, dx) - psi[i]) / STEP)


@jit(inline="always")
def _route_key(d, o):
    """Order of candidate ``d`` (steps from ψ) for a preferred heading ``o`` steps from ψ: the
    total turn |d| + |d − o| (on the circle of 2 _N_CAND steps), then |d − o|, then the right turn,
    as one integer (smaller first)."""
    full = 2 * _N_CAND
    to_pref = abs(d - o) % full
    to_pref = min(to_pref, full - to_pref)
    right = 0 if d <= 0 else 1
    return ((abs(d) + to_pref) * (full + 1) + to_pref) * 2 + right


@jit(inline="always")
def _nearest_conflict(pos, pc, gam, speed, vel, tidx, tdist, d_e, rs, i):
    """Distance, elevation and index of the nearest threat in conflict with heading ``pc``."""
    cg = math.cos(gam)
    ux, uy, uz = cg * math.cos(pc), cg * math.sin(pc), math.sin(gam)
    for q in range(tidx.shape[1]):
        j = tidx[i, q]
        if j < 0 or tdist[i, q] >= d_e:
            break
        miss, closing, rx, ry, rz = _pair_miss(pos, speed, vel, i, j, ux, uy, uz)
        if closing and miss < rs:
            return tdist[i, q], math.atan2(rz, math.hypot(rx, ry)), j
    return math.inf, 0.0, -1


#: :func:`_share`'s ``visit`` for arrays in UAV order
_IN_ORDER = np.empty(0, np.int64)


@jit
def _share(swarm, psi, common, out_psi, out_active, out_gain, n_swarms, visit):
    """Overall mechanism: the swarm's largest evasive heading change, flown by every member.
    Of equally large changes the first member's counts: members in row order, or, where
    ``visit`` has rows, rows ``visit[0], visit[1], ...`` (arrays in another order, e.g. the
    search's cell order, with ``visit`` the UAVs' rows: the same member is first)."""
    best = np.zeros(n_swarms)
    has = np.zeros(n_swarms, dtype=np.bool_)
    for u in range(swarm.shape[0]):
        i = visit[u] if visit.shape[0] > 0 else u
        if common[i] and out_active[i]:
            dev = _wrap(out_psi[i] - psi[i])
            if not has[swarm[i]] or abs(dev) > abs(best[swarm[i]]):
                best[swarm[i]], has[swarm[i]] = dev, True
    for i in range(swarm.shape[0]):
        s = swarm[i]
        if common[i] and has[s] and not out_active[i]:
            out_psi[i] = _wrap(psi[i] + best[s])
            out_gain[i] = 1.0
            out_active[i] = True


def evasion(s: Sense, out: RuleOutput | None = None) -> RuleOutput:
    n = s.pos.shape[0]
    if out is None:
        out = RuleOutput(np.empty(n), np.empty(n), np.empty(n, dtype=np.bool_), np.ones(n))
    worst = np.empty((n, 2 * _N_CAND + 1))
    _kernel(
        s.pos, s.psi, s.gamma, s.speed, s.vel, s.target, s.common, s.threats.idx, s.threats.dist,
        s.evasion_distance, s.collision_radius, s.gamma_max, worst, out.psi, out.gamma,
        out.active, out.gain,
    )  # fmt: skip
    if s.common.any():
        n_swarms = int(s.swarm.max()) + 1
        _share(s.swarm, s.psi, s.common, out.psi, out.active, out.gain, n_swarms, _IN_ORDER)
    return out


def evasion_reference(s: Sense) -> RuleOutput:
    """NumPy oracle of :func:`evasion` (vectorised over UAVs, candidates and threats)."""
    n = s.pos.shape[0]
    idx, dist = s.threats.idx, s.threats.dist
    valid = (idx >= 0) & (dist < s.evasion_distance[:, None])  # [N, k]
    valid &= np.cumprod(valid, axis=1).astype(bool)  # rows are sorted: stop at the first gap
    dev = np.arange(-_N_CAND, _N_CAND + 1)  # [C], columns by deviation
    pc = s.psi[:, None] + dev[None, :] * STEP  # [N, C]
    cg = np.cos(s.gamma)[:, None]
    u = np.stack(
        [cg * np.cos(pc), cg * np.sin(pc), np.broadcast_to(np.sin(s.gamma)[:, None], pc.shape)], -1
    )
    j = np.maximum(idx, 0)
    r = s.pos[j] - s.pos[:, None, :]  # [N, k, 3]
    vj = s.speed[j, None] * s.vel[j]  # [N, k, 3]
    w = vj[:, None, :, :] - (s.speed[:, None, None, None] * u[:, :, None, :])  # [N, C, k, 3]
    rr = np.broadcast_to(r[:, None], w.shape)
    rw = (rr * w).sum(-1)
    w2 = (w * w).sum(-1)
    closing = rw < 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(closing, np.minimum(-rw / np.where(closing, w2, 1.0), HORIZON), 0.0)
    miss = np.linalg.norm(rr + w * t[..., None], axis=-1)
    rs = (MISS_FACTOR * s.collision_radius)[:, None, None]
    conflict = valid[:, None, :] & closing & (miss < rs)  # [N, C, k]
    worst = np.where(conflict, miss, np.inf).min(axis=2)  # [N, C]
    free = np.isinf(worst)
    band = np.ones_like(free)
    for g in range(-GUARD, GUARD + 1):  # clear: the candidate and its guard band conflict-free
        shifted = np.ones_like(free)
        lo, hi = max(0, -g), min(free.shape[1], free.shape[1] - g)
        shifted[:, lo:hi] = free[:, lo + g : hi + g]
        band &= shifted
    # the nearest conflicting threat: of the current heading, else of the guard band's headings
    rows = np.arange(n)
    look = [_N_CAND] + [c for g in range(1, GUARD + 1) for c in (_N_CAND - g, _N_CAND + g)]
    near_d, near_q = np.full(n, np.inf), np.zeros(n, np.int64)
    for col in look:
        hit = conflict[:, col, :].any(axis=1) & np.isinf(near_d)
        q = np.argmax(conflict[:, col, :], axis=1)  # rows are sorted: first conflict is nearest
        near_d = np.where(hit, dist[rows, q], near_d)
        near_q = np.where(hit, q, near_q)
    active = np.isfinite(near_d)
    half = (np.arange(2 * _N_CAND + 1) + 1) // 2
    order = np.where(
        np.arange(half.size) == 0, 0, np.where(np.arange(half.size) % 2 == 1, -half, half)
    )
    order = order + _N_CAND  # columns in order of |deviation|, right turn first
    # the route key of every candidate (see _route_key): total turn, then turn to ψ_p, then right
    tx, ty = s.target[:, 0] - s.pos[:, 0], s.target[:, 1] - s.pos[:, 1]
    with np.errstate(invalid="ignore"):
        has = tx * tx + ty * ty > 1e-18
    pref = np.arctan2(np.where(has, ty, 0.0), np.where(has, tx, 1.0))
    near_j = np.maximum(idx[rows, near_q], 0)
    same_way = (s.vel * s.vel[near_j]).sum(axis=1) > 0.0  # else opposing: the seed's order
    same_way &= ~s.common  # the overall mechanism's common picture: the seed's order
    o = np.where(has & same_way, np.round(wrap_angle(pref - s.psi) / STEP), 0).astype(np.int64)
    full = 2 * _N_CAND
    to_pref = np.abs(dev[None, :] - o[:, None]) % full
    to_pref = np.minimum(to_pref, full - to_pref)
    key = ((np.abs(dev)[None, :] + to_pref) * (full + 1) + to_pref) * 2 + (dev > 0)[None, :]
    big = np.iinfo(np.int64).max
    clear_c, free_c = np.where(band, key, big), np.where(free, key, big)
    best_clear = np.argmin(clear_c, axis=1)
    best_free = np.argmin(free_c, axis=1)
    worst_o = worst[:, order]
    best_any = order[np.argmax(np.where(free[:, order], -np.inf, worst_o), axis=1)]
    choice = np.where(band.any(axis=1), best_clear, np.where(free.any(axis=1), best_free, best_any))
    psi_e = wrap_angle(pc[rows, choice])
    rn = r[rows, near_q]
    elev = np.arctan2(rn[:, 2], np.hypot(rn[:, 0], rn[:, 1]))
    gap = near_d - s.collision_radius
    span = s.evasion_distance - near_d
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(gap * GAIN_MAX <= span, GAIN_MAX, span / gap)
    gain = np.where(free.any(axis=1), gain, np.maximum(gain, 1.0))
    out_psi = np.where(active, psi_e, s.psi)
    out_gain = np.where(active, gain, 1.0)
    if s.common.any():
        n_swarms = int(s.swarm.max()) + 1
        devs = wrap_angle(out_psi - s.psi)
        best, has = np.zeros(n_swarms), np.zeros(n_swarms, dtype=bool)
        for i in range(n):  # the reference may loop: it is the oracle, not the hot path
            g = s.swarm[i]
            if s.common[i] and active[i] and (not has[g] or abs(devs[i]) > abs(best[g])):
                best[g], has[g] = devs[i], True
        shared = s.common & has[s.swarm] & ~active
        out_psi = np.where(shared, wrap_angle(s.psi + best[s.swarm]), out_psi)
        out_gain = np.where(shared, 1.0, out_gain)
        active = active | shared
    return RuleOutput(
        out_psi,
        np.where(active & ~np.isinf(near_d), -s.gamma_max * np.sin(elev), s.gamma),
        active,
        out_gain,
    )


EVASION = Rule("evasion", evasion, evasion_reference, "seed eqs (28)-(32)")
