"""Dispersion: fly away from the members closer than the minimum interval (seed eqs 20–23), now or
within the time it takes to fly that interval.

The seed's rule flies away from the centroid of the members closer than ``d_min`` (the interval in
force, which the member mechanism widens), at the scenario's constant weight. Measured on swarms of
20–100 that reading collides (docs/model.md §4): the centroid cancels for a member inside a dense
group, position alone cannot tell a mate flying alongside from one closing at 40 m/s, and a constant
weight acts as strongly on a mate at ``d_min`` as on one about to touch. This rule keeps the seed's
form (away from the close members, active when any is close) and makes three changes:

- **closing mates count early.** For each sensed mate j, with r = p_j - p_i and w = v_j - v_i, the
  pair's nearest distance over the next ``tau = d_min / V_i`` seconds of straight flight is
  ``d_p = |r + w t_c|``, ``t_c = clip(-(r.w)/|w|^2, 0, tau)``. The mate counts when ``d_p < d_min``;
  with ``tau = 0`` (or parallel flight) this is the seed's "closer than d_min".
- **each mate pushes by its urgency** (the form of the seed's evasion weight, eq. 32):
  ``a_j = (d_min - d_p) / (d_p - R_c)``, 0 at ``d_min``, 1 half-way, unbounded at the collision
  radius (``GAIN_MAX`` inside it).
- **the direction is the urgency-weighted sum of the away directions** ``-unit(r + w t_c)``
  (``-unit(r)`` when the predicted miss is ~0), and the rule's situational gain (the blend's g_ik,
  docs/model.md §2) is the length of that sum, ``|sum_j a_j e_j|``. A member squeezed evenly from
  two sides is not thrown in an arbitrary direction at full weight; the nearest, fastest-closing
  mate dominates both the direction and the weight, and its weight grows without bound as it
  closes, so it overrides every other rule before the pair can touch.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel, prange
from .base import EPS, Rule, RuleOutput, Sense, angles_of_reference

__all__ = ["DISPERSION", "GAIN_MAX"]

#: urgency of a mate predicted inside the collision radius
GAIN_MAX = 1e6


@kernel(cost=4, width=5)  # each of k neighbours, with a square root
def _kernel(
    pos, vel, speed, psi, gamma, nbr, dmin, rc, out_psi, out_gamma, out_active, out_gain
):  # fmt: skip
    for i in prange(pos.shape[0]):
        out_psi[i], out_gamma[i], out_active[i], out_gain[i] = psi[i], gamma[i], False, 1.0
        tau = dmin[i] / speed[i]
        span = dmin[i] - rc[i]
        sx = sy = sz = 0.0
        for q in range(nbr.shape[1]):
            j = nbr[i, q]
            if j < 0:
                break
            rx, ry, rz = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2]
            wx = speed[j] * vel[j, 0] - speed[i] * vel[i, 0]
            wy = speed[j] * vel[j, 1] - speed[i] * vel[i, 1]
            wz = speed[j] * vel[j, 2] - speed[i] * vel[i, 2]
            ww = wx * wx + wy * wy + wz * wz
            t = 0.0
            if ww > EPS * EPS:
                t = min(max(-(rx * wx + ry * wy + rz * wz) / ww, 0.0), tau)
            mx, my, mz = rx + wx * t, ry + wy * t, rz + wz * t
            dp = math.sqrt(mx * mx + my * my + mz * mz)
            if dp >= dmin[i]:
                continue
            gap = dp - rc[i]
            a = GAIN_MAX if gap * GAIN_MAX <= dmin[i] - dp else (dmin[i] - dp) / gap
            if dp <= EPS:  # predicted to meet head-on: away from where the mate is now
                mx, my, mz = rx, ry, rz
                dp = math.sqrt(mx * mx + my * my + mz * mz)
                if dp <= EPS:
                    continue
            sx -= a * mx / dp
            sy -= a * my / dp
            sz -= a * mz / dp
        g = math.sqrt(sx * sx + sy * sy + sz * sz)
        if g > EPS and span > 0.0:
            out_psi[i] = math.atan2(sy, sx)
            out_gamma[i] = math.atan2(sz, math.hypot(sx, sy))
            out_active[i] = True
            out_gain[i] = g


def dispersion(s: Sense, out: RuleOutput | None = None) -> RuleOutput:
    n = s.pos.shape[0]
    if out is None:
        out = RuleOutput(np.empty(n), np.empty(n), np.empty(n, dtype=np.bool_), np.ones(n))
    elif out.gain is None:
        out = RuleOutput(out.psi, out.gamma, out.active, np.ones(n))
    _kernel(
        s.pos, s.vel, s.speed, s.psi, s.gamma, s.mates.idx, s.min_interval, s.collision_radius,
        out.psi, out.gamma, out.active, out.gain,
    )  # fmt: skip
    return out


def dispersion_reference(s: Sense) -> RuleOutput:
    """NumPy oracle of :func:`dispersion` (vectorised over UAVs and mates)."""
    idx = s.mates.idx
    valid = idx >= 0
    j = np.maximum(idx, 0)
    dmin, rc = s.min_interval[:, None], s.collision_radius[:, None]
    r = s.pos[j] - s.pos[:, None, :]  # [N, k, 3]
    v = s.speed[:, None] * s.vel
    w = v[j] - v[:, None, :]
    ww = (w * w).sum(-1)
    moving = ww > EPS * EPS
    tau = (s.min_interval / s.speed)[:, None]
    t = np.where(moving, np.clip(-(r * w).sum(-1) / np.where(moving, ww, 1.0), 0.0, tau), 0.0)
    m = r + w * t[..., None]
    dp = np.linalg.norm(m, axis=-1)
    close = valid & (dp < dmin)
    gap = dp - rc
    a = np.where(gap * GAIN_MAX <= dmin - dp, GAIN_MAX, (dmin - dp) / np.where(gap > 0, gap, 1.0))
    head_on = dp <= EPS
    m = np.where(head_on[..., None], r, m)
    dm = np.linalg.norm(m, axis=-1)
    close &= dm > EPS
    e = -m / np.where(dm > EPS, dm, 1.0)[..., None]
    s_vec = np.where(close[..., None], a[..., None] * e, 0.0).sum(axis=1)
    g = np.linalg.norm(s_vec, axis=1)
    active = (g > EPS) & (s.min_interval - s.collision_radius > 0)
    p, gm = angles_of_reference(s_vec)
    return RuleOutput(
        np.where(active, p, s.psi), np.where(active, gm, s.gamma), active, np.where(active, g, 1.0)
    )


DISPERSION = Rule("dispersion", dispersion, dispersion_reference, "seed eqs (20)-(23)")
