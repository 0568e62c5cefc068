"""Homing (the seed's "self-guidance"): fly toward the tracking signal (seed eqs 18–19).

The tracking signal is the swarm's goal or its current waypoint (``Sense.target``); the simulator
moves the swarm on to its next waypoint once the swarm's centroid is inside the capture radius.
Active wherever a target is set.
"""

from __future__ import annotations

import numpy as np

from .._jit import kernel, prange
from .base import EPS, Rule, RuleOutput, Sense, angles_of, output_from_directions

__all__ = ["HOMING"]


@kernel(cost=4)  # one bearing per UAV
def _kernel(pos, psi, gamma, target, out_psi, out_gamma, out_active):
    for i in prange(pos.shape[0]):
        dx, dy, dz = target[i, 0] - pos[i, 0], target[i, 1] - pos[i, 1], target[i, 2] - pos[i, 2]
        out_psi[i], out_gamma[i], out_active[i] = psi[i], gamma[i], False
        # a NaN target (no goal) fails this comparison too
        if dx * dx + dy * dy + dz * dz > EPS * EPS:
            out_psi[i], out_gamma[i] = angles_of(dx, dy, dz)
            out_active[i] = True


def homing(s: Sense, out: RuleOutput | None = None) -> RuleOutput:
    out = RuleOutput.empty(s.pos.shape[0]) if out is None else out
    _kernel(s.pos, s.psi, s.gamma, s.target, out.psi, out.gamma, out.active)
    return out


def homing_reference(s: Sense) -> RuleOutput:
    has = np.isfinite(s.target).all(axis=1)
    d = np.where(has[:, None], s.target - s.pos, 0.0)
    return output_from_directions(d, has, s.psi, s.gamma)


HOMING = Rule("homing", homing, homing_reference, "seed eqs (18)-(19)")
