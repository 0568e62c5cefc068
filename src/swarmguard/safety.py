"""The decision layer: classify every UAV pair on the security domain and filter turn commands.

For each UAV i and each sensed UAV j (a mate or a threat), the pair's relative state in i's frame,
the air3D state of ``reach.dynamics.Air3D``, is::

    x_r, y_r = R(−ψ_i) (p_j − p_i),    ψ_r = wrap(ψ_j − ψ_i)

Each pair is then classified (seed §3.3, §4.2) on two value tables over that state:

- **free**: outside the conflict set (``C ≥ 0``). The flight rules act alone.
- **conflict**: inside the conflict set but in the victory domain (``C < 0 ≤ V``). The rule command
  is kept if it lies in the safe interval of turn rates, and projected onto it otherwise (a
  least-restrictive filter). With several neighbours, their intervals are intersected; if the
  intersection is empty, the UAV acts on the most critical pair (the smallest V).
- **emergency**: inside the unavoidable set (``V < 0``). The UAV takes the best max–min control
  against its most critical pair.

This module is pure array code over ``[N, k]`` pairs: one call classifies and filters the swarm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kinematics import wrap_angle
from .reach.domain import Domain, safe_interval
from .reach.dynamics import Air3D
from .reach.interpolate import interpolate

__all__ = ["CONFLICT", "EMERGENCY", "FREE", "SafetyTables", "filter_rates", "relative_states"]

FREE, CONFLICT, EMERGENCY = 0, 1, 2


@dataclass(frozen=True, eq=False)
class SafetyTables:
    """The two tables the layer reads, for one pair of airframes.

    Attributes:
        victory: victory domain (V ≥ 0 inside) of the UAV against the other, worst case.
        conflict: no-manoeuvre conflict set's value function C on the same grid (C < 0 inside).
        dynamics: the pair's game (speeds, turn-rate bounds).
    """

    victory: Domain
    conflict: np.ndarray
    dynamics: Air3D


def relative_states(pos: np.ndarray, psi: np.ndarray, nbr: np.ndarray) -> np.ndarray:
    """Air3D states ``[N, k, 3]`` of every (UAV, neighbour) pair; NaN rows where ``nbr`` is -1."""
    j = np.maximum(nbr, 0)
    d = pos[j, :2] - pos[:, None, :2]
    c, s = np.cos(psi)[:, None], np.sin(psi)[:, None]
    out = np.stack(
        [
            c * d[..., 0] + s * d[..., 1],
            -s * d[..., 0] + c * d[..., 1],
            wrap_angle(psi[j] - psi[:, None]),
        ],
        -1,
    )
    return np.where((nbr >= 0)[..., None], out, np.nan)


def filter_rates(
    tables: SafetyTables,
    pos: np.ndarray,
    psi: np.ndarray,
    nbr: np.ndarray,
    command: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Filter the commanded heading rates ``[N]`` [rad/s] on the pairs in ``nbr`` ``[N, k]``.

    Pairs whose relative state lies outside the tables' grid are free (too far to matter).

    Returns:
        ``(rates [N], class [N])``: the filtered rates, and each UAV's class (its worst pair).
    """
    n, k = nbr.shape
    rates = command.astype(float).copy()
    cls = np.zeros(n, dtype=np.int8)
    if n == 0 or k == 0:
        return rates, cls
    x = relative_states(pos, psi, nbr).reshape(-1, 3)
    g = tables.victory.grid
    inside = (
        np.isfinite(x).all(axis=1)
        & (x[:, 0] >= g.lo[0]) & (x[:, 0] <= g.hi[0])
        & (x[:, 1] >= g.lo[1]) & (x[:, 1] <= g.hi[1])
    )  # fmt: skip
    if not inside.any():
        return rates, cls
    pts = x[inside]
    c_val = interpolate(g, tables.conflict, pts)
    lo, hi, empty, u_star, v_val = safe_interval(tables.victory, tables.dynamics, pts, dt)
    pair_cls = np.where(v_val < 0, EMERGENCY, np.where(c_val < 0, CONFLICT, FREE))
    owner = np.flatnonzero(inside) // k
    umax = float(tables.dynamics.u_max[0])
    # per UAV: intersection of the conflict pairs' intervals, and the most critical pair
    lo_u = np.full(n, -umax)
    hi_u = np.full(n, umax)
    act = pair_cls >= CONFLICT
    np.maximum.at(lo_u, owner[act], lo[act])
    np.minimum.at(hi_u, owner[act], hi[act])
    crit_v = np.full(n, np.inf)
    np.minimum.at(crit_v, owner[act], v_val[act])
    np.maximum.at(cls, owner, pair_cls.astype(np.int8))
    is_crit = act & (v_val == crit_v[owner])
    crit_u = np.zeros(n)
    crit_u[owner[is_crit]] = u_star[is_crit]
    any_empty = np.zeros(n, dtype=bool)
    np.logical_or.at(any_empty, owner[act], empty[act])
    conflict_uav = cls == CONFLICT
    feasible = conflict_uav & (lo_u <= hi_u) & ~any_empty
    rates = np.where(feasible, np.clip(rates, lo_u, hi_u), rates)
    fallback = (conflict_uav & ~feasible) | (cls == EMERGENCY)
    rates = np.where(fallback, crit_u, rates)
    return rates, cls
