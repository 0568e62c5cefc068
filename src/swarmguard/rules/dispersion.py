"""Dispersion: fly away from the centroid of the members closer than the minimum interval
(seed eqs 20–23).

With ``c`` the mean position of the sensed members at distance < ``d_min`` (the interval in force,
which the member mechanism widens), the desired direction is ``p_i - c``. Active when any member is
that close. The weight is the scenario's constant weight, as in the seed (a weight growing as the
nearest member closes in was tried and measured no safer; see docs/model.md).
"""

from __future__ import annotations

import numpy as np

from .._jit import kernel, prange
from .base import EPS, Rule, RuleOutput, Sense, angles_of, output_from_directions

__all__ = ["DISPERSION"]


@kernel
def _kernel(pos, psi, gamma, nbr, dist, dmin, out_psi, out_gamma, out_active):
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
        out_psi[i], out_gamma[i], out_active[i] = psi[i], gamma[i], False
        if m > 0:
            dx, dy, dz = pos[i, 0] - sx / m, pos[i, 1] - sy / m, pos[i, 2] - sz / m
            if dx * dx + dy * dy + dz * dz > EPS * EPS:
                out_psi[i], out_gamma[i] = angles_of(dx, dy, dz)
                out_active[i] = True


def dispersion(s: Sense, out: RuleOutput | None = None) -> RuleOutput:
    out = RuleOutput.empty(s.pos.shape[0]) if out is None else out
    _kernel(
        s.pos, s.psi, s.gamma, s.mates.idx, s.mates.dist, s.min_interval,
        out.psi, out.gamma, out.active,
    )  # fmt: skip
    return out


def dispersion_reference(s: Sense) -> RuleOutput:
    close = (s.mates.idx >= 0) & (s.mates.dist < s.min_interval[:, None])
    m = close.sum(axis=1)
    pts = np.where(close[..., None], s.pos[np.maximum(s.mates.idx, 0)], 0.0)
    centroid = pts.sum(axis=1) / np.maximum(m, 1)[:, None]
    return output_from_directions(s.pos - centroid, m > 0, s.psi, s.gamma)


DISPERSION = Rule("dispersion", dispersion, dispersion_reference, "seed eqs (20)-(23)")
