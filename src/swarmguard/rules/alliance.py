"""Alliance: fly along the mean velocity of the members within the detection distance
(seed eqs 24–27).

The desired angles are those of the mean of the sensed members' unit flight directions (all members fly
at the swarm's speed, so this is the mean velocity direction). Active when at least one member is sensed
and their directions do not cancel.
"""

from __future__ import annotations

import numpy as np

from .._jit import kernel, prange
from .base import EPS, Rule, RuleOutput, Sense, angles_of, output_from_directions

__all__ = ["ALLIANCE"]


@kernel(cost=2, width=3)  # reads each of k neighbours once
def _kernel(vel, psi, gamma, nbr, out_psi, out_gamma, out_active):
    for i in prange(vel.shape[0]):
        sx = sy = sz = 0.0
        m = 0
        for q in range(nbr.shape[1]):
            j = nbr[i, q]
            if j < 0:
                break
            sx += vel[j, 0]
            sy += vel[j, 1]
            sz += vel[j, 2]
            m += 1
        out_psi[i], out_gamma[i], out_active[i] = psi[i], gamma[i], False
        if m > 0 and sx * sx + sy * sy + sz * sz > (EPS * m) ** 2:
            out_psi[i], out_gamma[i] = angles_of(sx, sy, sz)
            out_active[i] = True


def alliance(s: Sense, out: RuleOutput | None = None) -> RuleOutput:
    out = RuleOutput.empty(s.pos.shape[0]) if out is None else out
    _kernel(s.vel, s.psi, s.gamma, s.mates.idx, out.psi, out.gamma, out.active)
    return out


def alliance_reference(s: Sense) -> RuleOutput:
    valid = s.mates.idx >= 0
    m = valid.sum(axis=1)
    v = np.where(valid[..., None], s.vel[np.maximum(s.mates.idx, 0)], 0.0).sum(axis=1)
    return output_from_directions(v / np.maximum(m, 1)[:, None], m > 0, s.psi, s.gamma)


ALLIANCE = Rule("alliance", alliance, alliance_reference, "seed eqs (24)-(27)")
