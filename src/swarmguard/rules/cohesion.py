"""Cohesion: fly toward the centroid of the members within the detection distance (seed eqs 10–13).

``psi_c = atan2(yc - yi, xc - xi)``, ``gamma_c = atan2(zc - zi, ||(xc - xi, yc - yi)||)`` with ``c``
the mean position of the (at most k) sensed members. Active when at least one member is sensed.
"""

from __future__ import annotations

import numpy as np

from .._jit import kernel, prange
from .base import EPS, Rule, RuleOutput, Sense, angles_of, output_from_directions

__all__ = ["COHESION"]


@kernel(cost=2, width=3)  # reads each of k neighbours once
def _kernel(pos, psi, gamma, nbr, out_psi, out_gamma, out_active):
    for i in prange(pos.shape[0]):
        sx = sy = sz = 0.0
        m = 0
        for q in range(nbr.shape[1]):
            j = nbr[i, q]
            if j < 0:
                break
            sx += pos[j, 0]
            sy += pos[j, 1]
            sz += pos[j, 2]
            m += 1
        out_psi[i], out_gamma[i], out_active[i] = psi[i], gamma[i], False
        if m > 0:
            dx, dy, dz = sx / m - pos[i, 0], sy / m - pos[i, 1], sz / m - pos[i, 2]
            if dx * dx + dy * dy + dz * dz > EPS * EPS:
                out_psi[i], out_gamma[i] = angles_of(dx, dy, dz)
                out_active[i] = True


def cohesion(s: Sense, out: RuleOutput | None = None) -> RuleOutput:
    out = RuleOutput.empty(s.pos.shape[0]) if out is None else out
    _kernel(s.pos, s.psi, s.gamma, s.mates.idx, out.psi, out.gamma, out.active)
    return out


def cohesion_reference(s: Sense) -> RuleOutput:
    valid = s.mates.idx >= 0
    m = valid.sum(axis=1)
    pts = np.where(valid[..., None], s.pos[np.maximum(s.mates.idx, 0)], 0.0)
    centroid = pts.sum(axis=1) / np.maximum(m, 1)[:, None]
    return output_from_directions(centroid - s.pos, m > 0, s.psi, s.gamma)


COHESION = Rule("cohesion", cohesion, cohesion_reference, "seed eqs (10)-(13)")
