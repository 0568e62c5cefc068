"""Dispersion: fly away from the centroid of the members closer than the minimum interval
(seed eqs 20–23).

With ``c`` the mean position of the sensed members at distance < ``d_min`` (the interval in force,
which the member mechanism widens), the desired direction is ``p_i - c``. Active when any member is
that close.

Weight: the seed gives dispersion a constant weight. In a weighted *average* of deviations (eqs 8–9) a
constant weight cannot guarantee separation: the other rules dilute it however close the members get
(measured in docs/model.md). So, as the seed does for the evasion weight (eq. 32), the weight grows as
the nearest member closes in::

    gain = max(1, (d_min - R_c) / (d_near - R_c)),   unbounded as d_near -> R_c

``d_near`` is the nearest sensed member's distance and ``R_c`` the collision radius; at ``d_min`` the
gain is 1, so the scenario weight is the weight at the edge of the interval.
"""

from __future__ import annotations

import numpy as np

from .._jit import pjit, prange
from .base import EPS, Rule, RuleOutput, Sense, angles_of, output_from_directions

__all__ = ["DISPERSION"]

#: gain once the nearest member is inside the collision radius (dominates any weight mix)
GAIN_MAX = 1e6


@pjit
def _kernel(pos, psi, gamma, nbr, dist, dmin, rc, out_psi, out_gamma, out_active, out_gain):
    for i in prange(pos.shape[0]):
        sx = sy = sz = 0.0
        m = 0
        for q in range(nbr.shape[1]):
            j = nbr[i, q]
            if j < 0 or dist[i, q] >= dmin[i]:
                break  # rows are sorted by distance
            sx += pos[j, 0]
            sy += pos[j, 1]
            sz += pos[j, 2]
            m += 1
        out_psi[i], out_gamma[i], out_active[i], out_gain[i] = psi[i], gamma[i], False, 1.0
        if m > 0:
            dx, dy, dz = pos[i, 0] - sx / m, pos[i, 1] - sy / m, pos[i, 2] - sz / m
            if dx * dx + dy * dy + dz * dz > EPS * EPS:
                out_psi[i], out_gamma[i] = angles_of(dx, dy, dz)
                out_active[i] = True
                gap = dist[i, 0] - rc[i]
                span = dmin[i] - rc[i]
                out_gain[i] = GAIN_MAX if gap * GAIN_MAX <= span else max(1.0, span / gap)


def dispersion(s: Sense) -> RuleOutput:
    n = s.pos.shape[0]
    out = RuleOutput(np.empty(n), np.empty(n), np.empty(n, dtype=np.bool_), np.empty(n))
    _kernel(
        s.pos, s.psi, s.gamma, s.mates.idx, s.mates.dist, s.min_interval, s.collision_radius,
        out.psi, out.gamma, out.active, out.gain,
    )  # fmt: skip
    return out


def dispersion_reference(s: Sense) -> RuleOutput:
    close = (s.mates.idx >= 0) & (s.mates.dist < s.min_interval[:, None])
    m = close.sum(axis=1)
    pts = np.where(close[..., None], s.pos[np.maximum(s.mates.idx, 0)], 0.0)
    centroid = pts.sum(axis=1) / np.maximum(m, 1)[:, None]
    out = output_from_directions(s.pos - centroid, m > 0, s.psi, s.gamma)
    gap = s.mates.dist[:, 0] - s.collision_radius
    span = s.min_interval - s.collision_radius
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(gap * GAIN_MAX <= span, GAIN_MAX, np.maximum(1.0, span / gap))
    return RuleOutput(out.psi, out.gamma, out.active, np.where(out.active, gain, 1.0))


DISPERSION = Rule("dispersion", dispersion, dispersion_reference, "seed eqs (20)-(23)")
