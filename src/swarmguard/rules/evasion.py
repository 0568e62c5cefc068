"""Evasion: the sixth rule, turning away from collision threats (seed eqs 28–32).

In the seed, the evasive angles are the current ones plus transformation functions of where the
threats lie relative to the UAV: one in the horizontal plane (eqs 28–29) and one in the vertical plane
(eqs 30–31). Their form was lost. We read "where the threat lies" as its position *and* its motion
relative to the UAV, because a threat's bearing alone cannot tell a threat that will pass from one
that will hit.

**Horizontal transformation** (eqs 28–29). For a candidate heading ψ_c, each threat j (position
p_j, velocity v_j) is checked against straight flight at ψ_c, over a horizon T_h:

    r = p_j - p_i,   w = v_j - V u(ψ_c),   t* = -(r·w)/|w|^2,   miss = |r + w t*|

The pair is in conflict when 0 < t* < T_h and miss < R_s. The evasive heading ψ_e is the candidate
closest to the current heading (in steps of 5°, both ways) with no conflict. If every candidate is
in conflict, it is the one with the largest smallest miss distance. Ties go to the right turn, so
two UAVs meeting head-on both turn right, as the rules of the air say.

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

__all__ = ["EVASION", "GAIN_MAX", "HORIZON", "MISS_FACTOR", "STEP"]

#: gain once the threat is inside the collision radius
GAIN_MAX = 1e6
#: required miss distance, in collision radii
MISS_FACTOR = 4.0
#: look-ahead horizon of the conflict check [s]
HORIZON = 20.0
#: candidate heading step [rad], and how many candidates each way (up to 180 degrees)
STEP = math.radians(5.0)
_N_CAND = 36


@jit(inline="always")
def _miss(rx, ry, rz, wx, wy, wz):
    """Time of closest approach t* and miss distance of a straight relative motion."""
    w2 = wx * wx + wy * wy + wz * wz
    if w2 <= 1e-12:
        return math.inf, math.sqrt(rx * rx + ry * ry + rz * rz)
    t = -(rx * wx + ry * wy + rz * wz) / w2
    mx, my, mz = rx + wx * t, ry + wy * t, rz + wz * t
    return t, math.sqrt(mx * mx + my * my + mz * mz)


@kernel
def _kernel(
    pos, psi, gamma, speed, vel, tidx, tdist, d_e, rc, gmax, out_psi, out_gamma, out_active, out_gain
):  # fmt: skip
    k = tidx.shape[1]
    for i in prange(pos.shape[0]):
        out_psi[i], out_gamma[i], out_active[i], out_gain[i] = psi[i], gamma[i], False, 1.0
        if tidx[i, 0] < 0 or tdist[i, 0] >= d_e[i]:
            continue
        rs = MISS_FACTOR * rc[i]
        cg = math.cos(gamma[i])
        best_psi, best_miss, found = psi[i], -1.0, False
        near_d, near_elev = math.inf, 0.0
        for m in range(2 * _N_CAND + 1):
            # candidates in order of |deviation|: 0, -step, +step, -2 step, ... (right turn first)
            half = (m + 1) // 2
            dev = 0.0 if m == 0 else (-half * STEP if m % 2 == 1 else half * STEP)
            pc = psi[i] + dev
            ux, uy, uz = cg * math.cos(pc), cg * math.sin(pc), math.sin(gamma[i])
            worst = math.inf
            for q in range(k):
                j = tidx[i, q]
                if j < 0 or tdist[i, q] >= d_e[i]:
                    break  # rows are sorted by distance
                rx, ry, rz = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2]
                wx = speed[j] * vel[j, 0] - speed[i] * ux
                wy = speed[j] * vel[j, 1] - speed[i] * uy
                wz = speed[j] * vel[j, 2] - speed[i] * uz
                t, miss = _miss(rx, ry, rz, wx, wy, wz)
                if t > 0.0 and t < HORIZON and miss < rs:
                    worst = min(worst, miss)
                    if m == 0 and tdist[i, q] < near_d:
                        near_d = tdist[i, q]
                        near_elev = math.atan2(rz, math.hypot(rx, ry))
            if m == 0 and worst == math.inf:
                break  # the current heading is conflict-free: nothing to evade
            if worst == math.inf:
                best_psi, found = pc, True
                break
            if worst > best_miss:
                best_psi, best_miss = pc, worst
        if near_d == math.inf:
            continue
        out_psi[i] = _wrap(best_psi)
        out_gamma[i] = -gmax[i] * math.sin(near_elev)
        out_active[i] = True
        gap = near_d - rc[i]
        span = d_e[i] - near_d
        out_gain[i] = GAIN_MAX if gap * GAIN_MAX <= span else span / gap
        if not found:
            out_gain[i] = max(out_gain[i], 1.0)


@jit
def _share(swarm, psi, common, out_psi, out_active, out_gain, n_swarms):
    """Overall mechanism: the swarm's largest evasive heading change, flown by every member."""
    best = np.zeros(n_swarms)
    has = np.zeros(n_swarms, dtype=np.bool_)
    for i in range(swarm.shape[0]):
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
    _kernel(
        s.pos, s.psi, s.gamma, s.speed, s.vel, s.threats.idx, s.threats.dist, s.evasion_distance,
        s.collision_radius, s.gamma_max, out.psi, out.gamma, out.active, out.gain,
    )  # fmt: skip
    if s.common.any():
        n_swarms = int(s.swarm.max()) + 1
        _share(s.swarm, s.psi, s.common, out.psi, out.active, out.gain, n_swarms)
    return out


def evasion_reference(s: Sense) -> RuleOutput:
    """NumPy oracle of :func:`evasion` (vectorised over UAVs and candidates)."""
    n = s.pos.shape[0]
    idx, dist = s.threats.idx, s.threats.dist
    valid = (idx >= 0) & (dist < s.evasion_distance[:, None])  # [N, k]
    m = np.arange(2 * _N_CAND + 1)
    half = (m + 1) // 2
    dev = np.where(m == 0, 0.0, np.where(m % 2 == 1, -half * STEP, half * STEP))  # [C]
    pc = s.psi[:, None] + dev[None, :]  # [N, C]
    cg = np.cos(s.gamma)[:, None]
    u = np.stack(
        [cg * np.cos(pc), cg * np.sin(pc), np.broadcast_to(np.sin(s.gamma)[:, None], pc.shape)], -1
    )
    j = np.maximum(idx, 0)
    r = s.pos[j] - s.pos[:, None, :]  # [N, k, 3]
    vj = s.speed[j, None] * s.vel[j]  # [N, k, 3]
    w = vj[:, None, :, :] - (s.speed[:, None, None, None] * u[:, :, None, :])  # [N, C, k, 3]
    rr = np.broadcast_to(r[:, None], w.shape)
    w2 = (w * w).sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(w2 > 1e-12, -(rr * w).sum(-1) / w2, np.inf)
    tt = np.where(np.isfinite(t), t, 0.0)
    miss = np.linalg.norm(rr + w * tt[..., None], axis=-1)
    rs = (MISS_FACTOR * s.collision_radius)[:, None, None]
    conflict = valid[:, None, :] & (t > 0) & (t < HORIZON) & (miss < rs)  # [N, C, k]
    worst = np.where(conflict, miss, np.inf).min(axis=2)  # [N, C]
    active = conflict[:, 0, :].any(axis=1)
    free = np.isinf(worst)
    first_free = np.where(free.any(axis=1), free.argmax(axis=1), -1)
    # when no candidate is free: the largest worst-miss, earliest candidate on ties
    best_any = np.argmax(np.where(free, -np.inf, worst), axis=1)
    choice = np.where(first_free >= 0, first_free, best_any)
    psi_e = wrap_angle(pc[np.arange(n), choice])
    near_q = np.argmax(conflict[:, 0, :], axis=1)  # rows are sorted: first conflict is nearest
    near_d = np.where(active, dist[np.arange(n), near_q], np.inf)
    rn = r[np.arange(n), near_q]
    elev = np.arctan2(rn[:, 2], np.hypot(rn[:, 0], rn[:, 1]))
    gap = near_d - s.collision_radius
    span = s.evasion_distance - near_d
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(gap * GAIN_MAX <= span, GAIN_MAX, span / gap)
    gain = np.where(first_free >= 0, gain, np.maximum(gain, 1.0))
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
