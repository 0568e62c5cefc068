"""Monte-Carlo pair campaign: a UAV against an adversarial pursuer, with and without the safety filter.

Each encounter starts at a random relative state (air3D coordinates) inside the victory domain. The
UAV's rule command is straight flight (turn rate 0); with ``safety=True`` the decision layer
(:func:`swarmguard.safety.filter_rates`) filters it. The other UAV pursues adversarially: it plays the
worst-case disturbance ``d* = argmin_d ∇V·f`` of the same table, within its turn-rate bound. The
relative dynamics are integrated with explicit Euler in time, and an encounter fails when the pair
comes inside the collision radius.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..reach.interpolate import gradient, interpolate
from ..safety import SafetyTables, filter_rates

__all__ = ["CampaignResult", "pair_campaign"]


@dataclass(frozen=True, eq=False)
class CampaignResult:
    """Per encounter: the start state ``[M, 3]``, its start value, whether it collided, and the
    closest approach [m]."""

    start: np.ndarray
    start_value: np.ndarray
    collided: np.ndarray
    closest: np.ndarray


def pair_campaign(
    tables: SafetyTables,
    n: int = 1000,
    seed: int = 0,
    duration: float = 6.0,
    dt: float = 0.01,
    safety: bool = True,
    margin: float = 0.5,
    collision_radius: float | None = None,
) -> CampaignResult:
    """Fly ``n`` pair encounters from random states with V ≥ ``margin`` (see the module doc).

    ``collision_radius`` (default: the tables' radius) is what counts as a collision. Tables built
    for a slightly larger radius give the filter a margin against the grid's discretisation error.
    """
    rc = tables.victory.radius if collision_radius is None else float(collision_radius)
    dyn, dom = tables.dynamics, tables.victory
    g = dom.grid
    rng = np.random.default_rng(seed)
    starts = []
    while sum(len(s) for s in starts) < n:
        cand = rng.uniform(g.lo, g.hi, (4 * n, 3))
        cand[:, :2] *= 0.7  # well inside the box, so the pair stays on the table
        v = interpolate(g, dom.values, cand)
        starts.append(cand[v >= margin])
    x = np.concatenate(starts)[:n]
    v0 = interpolate(g, dom.values, x)
    grad_table = gradient(g, dom.values)
    collided = np.zeros(n, dtype=bool)
    closest = np.hypot(x[:, 0], x[:, 1])
    zeros3 = np.zeros((n, 3))
    for _ in range(round(duration / dt)):
        # the evader at the origin heading east; the other at its relative state
        u = np.zeros(n)
        if safety:
            pos = np.concatenate([zeros3, np.c_[x[:, 0], x[:, 1], np.zeros(n)]])
            psi = np.concatenate([np.zeros(n), x[:, 2]])
            nbr = np.concatenate([np.arange(n, 2 * n), np.full(n, -1)])[:, None]
            u = filter_rates(tables, pos, psi, nbr, np.zeros(2 * n), dt)[0][:n]
        p = interpolate(g, grad_table, x)
        d = -np.sign((p * dyn.disturbance_jacobian(x)[..., 0]).sum(-1)) * dyn.d_max[0]
        xdot = dyn.open_loop(x) + dyn.control_jacobian(x)[..., 0] * u[:, None]
        xdot = xdot + dyn.disturbance_jacobian(x)[..., 0] * d[:, None]
        x = x + dt * xdot
        x[:, 2] = np.mod(x[:, 2], 2 * np.pi)
        r = np.hypot(x[:, 0], x[:, 1])
        closest = np.minimum(closest, r)
        collided |= r < rc
    return CampaignResult(np.concatenate(starts)[:n], v0, collided, closest)
