"""The decision layer: classify every UAV pair on the security domain and filter turn commands.

For each UAV i and each sensed UAV j (a mate or a threat), the pair's relative state in i's frame,
the air3D state of ``reach.dynamics.Air3D``, is::

    x_r, y_r = R(−ψ_i) (p_j − p_i),    ψ_r = wrap(ψ_j − ψ_i)

Each pair is then classified (seed §3.3, §4.2) on two value tables over that state:

- **free**: outside the conflict set (``C ≥ 0``). The flight rules act alone. A pair whose relative
  state lies off the tables' box is free too ("free, off table": too far to matter), and counted:
  the simulator reports how many sensed pairs were off the table (``SwarmState.off_table``).
- **conflict**: inside the conflict set but in the victory domain (``C < 0 ≤ V``). The rule command
  is kept if it lies in the safe interval of turn rates, and projected onto it otherwise (a
  least-restrictive filter). With several neighbours, their intervals are intersected; if the
  intersection is empty, the UAV acts on the most critical pair (the smallest V).
- **emergency**: inside the unavoidable set (``V < 0``). The UAV takes the best max–min control
  against its most critical pair.

This module is pure array code over ``[N, k]`` pairs: one call classifies and filters the swarm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .._jit import jit, kernel, prange
from ..kinematics import wrap_angle
from ..reach.domain import Domain, safe_interval
from ..reach.interpolate import gradient, interpolate
from ..reach.systems.air3d import Air3D

__all__ = [
    "CONFLICT",
    "EMERGENCY",
    "FREE",
    "SafetyTables",
    "filter_commands",
    "filter_commands_reference",
    "filter_rates",
    "filter_rates_air3d",
    "relative_states",
    "vertical_clearance",
]

FREE, CONFLICT, EMERGENCY = 0, 1, 2


@dataclass(frozen=True, eq=False)
class SafetyTables:
    """The two tables the layer reads, for one pair of airframes.

    Attributes:
        victory: victory domain (V ≥ 0 inside) of the UAV against the other, worst case.
        conflict: no-manoeuvre conflict set's value function C on the same grid (C < 0 inside).
        dynamics: the pair's game (speeds, turn-rate bounds).
        vertical_clearance: a pair whose altitudes differ by at least this [m] is free whatever its
            horizontal state: it cannot close vertically to the collision radius within the
            tables' horizon (see :func:`vertical_clearance`). ``inf``: every pair is planar.
    """

    victory: Domain
    conflict: np.ndarray
    dynamics: Air3D
    vertical_clearance: float = math.inf

    @cached_property
    def kernel_terms(self) -> tuple:
        """The tables as the compiled filter reads them (built once: a step should not pay for
        it)."""
        g, d = self.victory.grid, self.dynamics
        return (
            np.ascontiguousarray(g.lo, dtype=float), np.ascontiguousarray(g.spacing, dtype=float),
            np.ascontiguousarray(self.victory.values), np.ascontiguousarray(self.conflict),
            *self.gradients, float(d.va), float(d.vb), float(d.u_max[0]), float(d.d_max[0]),
            float(self.vertical_clearance),
        )  # fmt: skip

    @cached_property
    def gradients(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """∇V as three contiguous tables (for the compiled filter)."""
        g = gradient(self.victory.grid, self.victory.values)
        return tuple(np.ascontiguousarray(g[..., a]) for a in range(3))


def vertical_clearance(radius: float, climb_a: float, climb_b: float, horizon: float) -> float:
    """The altitude gap [m] above which a pair is vertically separated for ``horizon`` [s]:
    ``radius + (climb_a + climb_b) * horizon``, with ``climb_*`` the UAVs' largest vertical speeds
    V sin γ_max [m/s]. The collision ball of radius R lies inside the cylinder {ρ < R, |Δz| < R},
    so a pair this far apart in altitude cannot collide within ``horizon`` whatever both do, and
    the horizontal game need not constrain it this step (docs/model.md §10)."""
    if not (radius > 0 and climb_a >= 0 and climb_b >= 0 and horizon > 0):
        raise ValueError(
            "expected radius > 0, climb rates >= 0 and horizon > 0, "
            f"got {radius}, {climb_a}, {climb_b}, {horizon}"
        )
    return float(radius + (climb_a + climb_b) * horizon)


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
    return_off_table: bool = False,
):
    """Filter the commanded heading rates ``[N]`` [rad/s] on the pairs in ``nbr`` ``[N, k]``.

    Pairs whose relative state lies outside the tables' grid are free (too far to matter), and so
    are pairs whose altitudes differ by ``tables.vertical_clearance`` or more.

    Returns:
        ``(rates [N], class [N])``: the filtered rates, and each UAV's class (its worst pair);
        with ``return_off_table``, also ``off_table [N]`` (int64): each UAV's pairs that were free
        only because their relative state lay off the tables' box (vertically cleared pairs are
        not counted).
    """
    n, k = nbr.shape
    rates = command.astype(float).copy()
    cls = np.zeros(n, dtype=np.int8)
    off = np.zeros(n, dtype=np.int64)
    done = (rates, cls, off) if return_off_table else (rates, cls)
    if n == 0 or k == 0:
        return done
    x = relative_states(pos, psi, nbr).reshape(-1, 3)
    g = tables.victory.grid
    dz = np.abs(pos[np.maximum(nbr, 0), 2] - pos[:, None, 2]).reshape(-1)
    pair = np.isfinite(x).all(axis=1) & (dz < tables.vertical_clearance)
    on_box = (
        (x[:, 0] >= g.lo[0]) & (x[:, 0] <= g.hi[0]) & (x[:, 1] >= g.lo[1]) & (x[:, 1] <= g.hi[1])
    )
    inside = pair & on_box
    off += np.bincount(np.flatnonzero(pair & ~on_box) // k, minlength=n)
    if not inside.any():
        return done
    pts = x[inside]  # all on the table: the tables are never read off their box
    c_val = interpolate(g, tables.conflict, pts, outside="raise")
    lo, hi, empty, u_star, v_val = safe_interval(
        tables.victory, tables.dynamics, pts, dt, outside="raise"
    )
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
    return (rates, cls, off) if return_off_table else (rates, cls)


@jit(inline="always")
def _trilinear(t, ix, iy, ip, fx, fy, fp, n_p):
    ip1 = (ip + 1) % n_p
    c00 = t[ix, iy, ip] * (1 - fp) + t[ix, iy, ip1] * fp
    c01 = t[ix, iy + 1, ip] * (1 - fp) + t[ix, iy + 1, ip1] * fp
    c10 = t[ix + 1, iy, ip] * (1 - fp) + t[ix + 1, iy, ip1] * fp
    c11 = t[ix + 1, iy + 1, ip] * (1 - fp) + t[ix + 1, iy + 1, ip1] * fp
    return (c00 * (1 - fy) + c01 * fy) * (1 - fx) + (c10 * (1 - fy) + c11 * fy) * fx


@kernel
def _air3d_filter(
    pos, psi, nbr_a, nbr_b, on, gain, dpsi, rate_max, dt, lo, step, v_tab, c_tab, gx_tab, gy_tab,
    gp_tab, va, vb, umax, dmax, z_clear, out_rates, out_cls, out_off,
):  # fmt: skip
    # pairs are the rows of nbr_a then nbr_b (mates, then threats); a UAV with on[i] False is not
    # filtered (rate NaN, class free); its command is gain * dpsi saturated at rate_max.
    # out_off[i] counts its pairs that are free only because they lie off the table
    n_x, n_y, n_p = v_tab.shape
    two_pi = 2.0 * math.pi
    ka, kb = nbr_a.shape[1], nbr_b.shape[1]
    for i in prange(pos.shape[0]):
        if not on[i]:
            out_rates[i], out_cls[i], out_off[i] = math.nan, 0, 0
            continue
        lo_u, hi_u, crit_v, crit_u, cls, any_empty = -umax, umax, math.inf, 0.0, 0, False
        off = 0
        ci, si = math.cos(psi[i]), math.sin(psi[i])
        for q in range(ka + kb):
            j = nbr_a[i, q] if q < ka else nbr_b[i, q - ka]
            if j < 0 or abs(pos[j, 2] - pos[i, 2]) >= z_clear:
                continue  # no pair, or vertically separated
            dx, dy = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1]
            xr, yr = ci * dx + si * dy, -si * dx + ci * dy
            pr = (psi[j] - psi[i]) % two_pi
            sx, sy = (xr - lo[0]) / step[0], (yr - lo[1]) / step[1]
            if not (0.0 <= sx <= n_x - 1 and 0.0 <= sy <= n_y - 1):
                off += 1
                continue  # off the table: too far to matter (free, counted)
            ix, iy = min(int(sx), n_x - 2), min(int(sy), n_y - 2)
            sp = ((pr - lo[2]) / step[2]) % n_p
            ip = min(int(sp), n_p - 1)
            fx, fy, fp = sx - ix, sy - iy, sp - ip
            v = _trilinear(v_tab, ix, iy, ip, fx, fy, fp, n_p)
            c = _trilinear(c_tab, ix, iy, ip, fx, fy, fp, n_p)
            if c >= 0.0 and v >= 0.0:
                continue  # free pair
            gx = _trilinear(gx_tab, ix, iy, ip, fx, fy, fp, n_p)
            gy = _trilinear(gy_tab, ix, iy, ip, fx, fy, fp, n_p)
            gp = _trilinear(gp_tab, ix, iy, ip, fx, fy, fp, n_p)
            # air3D: min_d ∇V·f = a + b u (see reach.domain.safe_interval)
            a = gx * (-va + vb * math.cos(pr)) + gy * vb * math.sin(pr) - abs(gp) * dmax
            b = gx * yr - gy * xr - gp
            if dt > 0.0:
                a, b = v + dt * a, dt * b
            lo_p, hi_p = -umax, umax
            if b > 0.0:
                lo_p = -a / b
            elif b < 0.0:
                hi_p = -a / b
            empty = v < 0.0 or lo_p > umax or hi_p < -umax or lo_p > hi_p or (b == 0.0 and a < 0.0)
            lo_u = max(lo_u, min(max(lo_p, -umax), umax))
            hi_u = min(hi_u, min(max(hi_p, -umax), umax))
            any_empty = any_empty or empty
            cls = max(cls, EMERGENCY if v < 0.0 else CONFLICT)
            if v < crit_v:
                crit_v, crit_u = v, (umax if b >= 0.0 else -umax)
        out_cls[i] = cls
        out_off[i] = off
        rate = min(max(gain[i] * dpsi[i], -rate_max[i]), rate_max[i])
        if cls == CONFLICT and lo_u <= hi_u and not any_empty:
            rate = min(max(rate, lo_u), hi_u)
        elif cls >= CONFLICT:
            rate = crit_u
        out_rates[i] = rate


def filter_rates_air3d(tables: SafetyTables, pos, psi, nbr, command, dt, return_off_table=False):
    """Compiled :func:`filter_rates` for air3D tables (the same classification and projection)."""
    n = pos.shape[0]
    out = filter_commands(
        tables, pos, psi, nbr, np.full((n, 0), -1, np.int64), np.ones(n, np.bool_),
        np.ones(n), command, np.full(n, np.inf), dt,
    )  # fmt: skip
    return out if return_off_table else out[:2]


def filter_commands(tables: SafetyTables, pos, psi, mates, threats, on, gain, dpsi, rate_max, dt):
    """The decision layer as one compiled call, for the simulator: UAV i's command
    ``clip(gain·dpsi, ±rate_max)`` [rad/s] is filtered on its pairs ``mates`` ``[N, k]`` and
    ``threats`` ``[N, k']`` if ``on[i]``.

    Returns:
        ``(rates [N], class [N], off_table [N])``: the filtered rates (NaN where ``on`` is False:
        not filtered), each UAV's class, and the number of its pairs that were free only because
        they lay off the tables' box (int64, 0 where ``on`` is False).
        :func:`filter_commands_reference` is its NumPy oracle.
    """
    n = pos.shape[0]
    rates, cls, off = np.empty(n), np.empty(n, dtype=np.int8), np.empty(n, dtype=np.int64)
    _air3d_filter(
        pos, psi, mates, threats, on, gain, dpsi, rate_max, float(dt), *tables.kernel_terms,
        rates, cls, off,
    )  # fmt: skip
    return rates, cls, off


def filter_commands_reference(
    tables: SafetyTables, pos, psi, mates, threats, on, gain, dpsi, rate_max, dt
):
    """NumPy oracle of :func:`filter_commands` (through :func:`filter_rates`)."""
    command = np.clip(gain * dpsi, -rate_max, rate_max)
    pairs = np.where(on[:, None], np.concatenate([mates, threats], axis=1), -1)
    rates, cls, off = filter_rates(tables, pos, psi, pairs, command, dt, return_off_table=True)
    return np.where(on, rates, np.nan), cls, off
