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
- **emergency**: inside the unavoidable set (``V < 0``). The UAV takes the turn rate that
  maximises the worst of its pairs' predicted values (:func:`maximin_rate`); for one pair this is
  the best max–min control u* of that pair.

Each pair is read on the tables of its own two airframes: a :class:`TableSet` holds one
:class:`SafetyTables` per (airframe of the UAV, airframe of the other) present in the run, and
each UAV carries its airframe's index. A mate is filtered on the table of its own airframe, an
intruder on the table for that intruder.

This module is pure array code over ``[N, k]`` pairs: one call classifies and filters the swarm.
"""

from __future__ import annotations

import math
import types
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from .._jit import jit, kernel, prange
from ..kinematics import wrap_angle
from ..reach.domain import Domain
from ..reach.interpolate import gradient, interpolate
from ..reach.systems.air3d import Air3D

__all__ = [
    "CONFLICT",
    "EMERGENCY",
    "FREE",
    "SafetyTables",
    "TableSet",
    "filter_commands",
    "filter_commands_reference",
    "filter_rates",
    "filter_rates_air3d",
    "hold_direction",
    "maximin_rate",
    "relative_states",
    "stands_on",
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
        nominal: victory domain V₀ of the same pair against an other that holds its course
            (d_max = 0), on the same grid, read for the emergency pairs (V < 0): they are held
            on V₀ ≥ 0 where the worst case is lost (docs/model.md §10). None:
            those pairs are read on V as well.
    """

    victory: Domain
    conflict: np.ndarray
    dynamics: Air3D
    vertical_clearance: float = math.inf
    nominal: Domain | None = None

    def __post_init__(self):
        if self.nominal is not None and self.nominal.values.shape != self.victory.values.shape:
            raise ValueError(
                f"expected the nominal table on the victory table's grid "
                f"{self.victory.values.shape}, got {self.nominal.values.shape}"
            )

    @cached_property
    def nominal_dynamics(self) -> Air3D:
        """The game the emergency lines are read on: the other holds its course (d_max = 0)
        when a :attr:`nominal` table is present, the worst-case game otherwise."""
        if self.nominal is None:
            return self.dynamics
        return replace(self.dynamics, d_bound=0.0)

    @cached_property
    def nominal_gradients(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """∇V₀ as three contiguous tables (∇V when there is no nominal table)."""
        if self.nominal is None:
            return self.gradients
        g = gradient(self.nominal.grid, self.nominal.values)
        return tuple(np.ascontiguousarray(g[..., a]) for a in range(3))

    @property
    def nominal_values(self) -> np.ndarray:
        return self.victory.values if self.nominal is None else self.nominal.values

    @cached_property
    def as_set(self) -> TableSet:
        """These tables as the one table of a :class:`TableSet` for every pair (built once: the
        stacked kernel terms are not rebuilt at every call of the filter)."""
        return TableSet((self,), np.zeros((1, 1), np.int64))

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


@dataclass(frozen=True, eq=False)
class TableSet:
    """The decision layer's tables for a run: one :class:`SafetyTables` per pair of airframes.

    Attributes:
        tables: the distinct pair tables (all on grids of the same shape).
        pair: ``[C, C]`` int64, ``pair[a, b]`` is the index in ``tables`` of the table for a UAV of
            airframe ``a`` against one of airframe ``b``; -1 where airframe ``a`` never filters.
        airframes: ``C`` labels (for reports), e.g. ``(speed, turn-rate bound)``.
    """

    tables: tuple[SafetyTables, ...]
    pair: np.ndarray
    airframes: tuple = ()

    def __post_init__(self):
        pair = np.ascontiguousarray(self.pair, dtype=np.int64)
        if pair.ndim != 2 or pair.shape[0] != pair.shape[1]:
            raise ValueError(f"expected pair shaped [C, C], got {pair.shape}")
        if not self.tables or pair.max() >= len(self.tables) or pair.min() < -1:
            raise ValueError(f"expected pair indices in [-1, {len(self.tables)}), got {pair}")
        shapes = {t.victory.values.shape for t in self.tables}
        if len(shapes) != 1:
            raise ValueError(f"expected tables on grids of one shape, got {sorted(shapes)}")
        object.__setattr__(self, "pair", pair)

    @classmethod
    def of(cls, tables) -> TableSet:
        """``tables`` as a set: a :class:`SafetyTables` becomes the one table for every pair."""
        if isinstance(tables, TableSet):
            return tables
        return tables.as_set

    def table(self, a: int, b: int) -> SafetyTables:
        """The table for a UAV of airframe ``a`` against one of airframe ``b``."""
        t = int(self.pair[a, b])
        if t < 0:
            raise KeyError(f"airframe {a} does not filter")
        return self.tables[t]

    @cached_property
    def kernel_terms(self) -> tuple:
        """The stacked tables as the compiled filter reads them (built once)."""
        ts = self.tables
        return (
            self.pair,
            np.ascontiguousarray([t.victory.grid.lo for t in ts], dtype=float),
            np.ascontiguousarray([t.victory.grid.spacing for t in ts], dtype=float),
            np.ascontiguousarray(np.stack([t.victory.values for t in ts])),
            np.ascontiguousarray(np.stack([t.conflict for t in ts])),
            *(np.ascontiguousarray(np.stack([t.gradients[a] for t in ts])) for a in range(3)),
            np.array([float(t.dynamics.va) for t in ts]),
            np.array([float(t.dynamics.vb) for t in ts]),
            np.array([float(t.dynamics.u_max[0]) for t in ts]),
            np.array([float(t.dynamics.d_max[0]) for t in ts]),
            np.array([float(t.vertical_clearance) for t in ts]),
            np.ascontiguousarray(np.stack([t.nominal_values for t in ts])),
            *(np.ascontiguousarray(np.stack([t.nominal_gradients[a] for t in ts]))
              for a in range(3)),
            np.array([float(t.nominal_dynamics.d_max[0]) for t in ts]),
            np.array([float(getattr(t.dynamics, "va_band", 0.0)) for t in ts]),
            np.array([float(getattr(t.dynamics, "vb_band", 0.0)) for t in ts]),
            np.array([float(t.victory.radius) for t in ts]),
            np.array([float(t.victory.horizon) for t in ts]),
        )  # fmt: skip


#: two candidate turn rates whose worst predicted values differ by less than this [m] are a tie
TIE = 1e-9
#: in an emergency, worst-case lines that vary by less than this [m per step] over the safe
#: interval give no escape direction (the worst-case table is flat there); against a faster
#: other, a rate that raises the worst V by less than this does not recover it
FLAT = 1e-3
#: the multi-threat escape (:func:`_escape`): how many constant turn rates it tries (odd, so
#: that straight is one), its time step [s], the predicted miss [tables' radii] beyond which
#: every rate is as good, and the miss [m] within which two rates tie
ESCAPE_RATES, ESCAPE_STEP, ESCAPE_CLEAR, ESCAPE_TIE = 13, 0.1, 1.0, 0.5


def maximin_rate(a: np.ndarray, b: np.ndarray, umax: float) -> float:
    """The turn rate u in ``[−umax, umax]`` that maximises ``min_p (a_p + b_p u)``.

    The pairs' first-order predicted values ``V_p + dt (a_p + b_p u)`` are lines in u; their lower
    envelope is concave, so its maximum lies at ``±umax`` or where a rising line crosses a falling
    one. Candidates are taken in the order −umax, +umax, then the crossings; a later candidate wins
    only if it is better by more than :data:`TIE`. So a symmetric pair (``b = 0``, e.g. exactly
    head-on) turns right, as the evasion rule and the rules of the air do, and a single pair gets
    its best max–min control ``umax·sign(b)``.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(_maximin(a, b, np.zeros(a.shape[0], np.bool_), a.shape[0], False, -umax, umax)[0])


def _envelope(a, b, sel, m, only, u):
    # min over the first m lines (only those with sel, if only) at u
    f = math.inf
    for p in range(m):
        if only and not sel[p]:
            continue
        f = min(f, a[p] + b[p] * u)
    return f


def _maximin(a, b, sel, m, only, lo, hi):
    # (u, value): u in [lo, hi] maximising the envelope of _envelope(a, b, sel, m, only, .)
    best_u, best_f = lo, _envelope(a, b, sel, m, only, lo)
    f = _envelope(a, b, sel, m, only, hi)
    if f > best_f + TIE:
        best_u, best_f = hi, f
    for p in range(m):
        if b[p] <= 0.0 or (only and not sel[p]):
            continue
        for q in range(m):
            if b[q] >= 0.0 or (only and not sel[q]):
                continue
            u = (a[q] - a[p]) / (b[p] - b[q])
            if lo < u < hi:
                f = _envelope(a, b, sel, m, only, u)
                if f > best_f + TIE:
                    best_u, best_f = u, f
    return best_u, best_f


def _intersection(a, b, m, umax):
    """``[lo, hi]`` of u in ``[−umax, umax]`` with the first ``m`` lines ``a_p + b_p u ≥ 0``
    (lo > hi: empty)."""
    lo, hi = -umax, umax
    for p in range(m):
        if b[p] > 0.0:
            lo = max(lo, -a[p] / b[p])
        elif b[p] < 0.0:
            hi = min(hi, -a[p] / b[p])
        elif a[p] < 0.0:
            return umax, -umax
    return lo, hi


def _miss(geo, m, u, va, horizon):
    """The smallest predicted horizontal miss over the first ``m`` pairs, each less its tables'
    radius [m], within ``horizon`` [s]: the UAV (speed ``va``) turning at the constant rate ``u``,
    each other holding its course. ``geo`` ``[k, 6]``: per pair its relative state ``(x_r, y_r,
    ψ_r)`` in the UAV's frame, the other's speed, the tables' radius and (unused here) the pair's
    value V now (0 when the lines are rates, dt = 0)."""
    worst = math.inf
    n_t = math.ceil(horizon / ESCAPE_STEP)
    for s in range(n_t + 1):
        t = s * ESCAPE_STEP
        if abs(u) > 1e-9:  # the UAV on its arc, in the frame it had at t = 0
            ux, uy = va * math.sin(u * t) / u, va * (1.0 - math.cos(u * t)) / u
        else:
            ux, uy = va * t, 0.0
        for p in range(m):
            ox = geo[p, 0] + geo[p, 3] * math.cos(geo[p, 2]) * t
            oy = geo[p, 1] + geo[p, 3] * math.sin(geo[p, 2]) * t
            worst = min(worst, math.hypot(ox - ux, oy - uy) - geo[p, 4])
    return worst


def _escape(geo, m, va, umax, horizon, fallback):
    """The multi-threat escape (docs/model.md §10): of :data:`ESCAPE_RATES` constant turn rates
    spread over ``[−umax, umax]`` and ``fallback``, the one whose :func:`_miss` (capped at
    :data:`ESCAPE_CLEAR` radii) is largest; rates within :data:`ESCAPE_TIE` of the best go to the
    one nearest ``fallback`` (the max–min rate of the held lines)."""
    clear = ESCAPE_CLEAR * geo[0, 4]
    best = min(_miss(geo, m, fallback, va, horizon), clear)
    for c in range(ESCAPE_RATES):
        best = max(best, min(_miss(geo, m, umax * (2.0 * c / (ESCAPE_RATES - 1) - 1.0), va,
                                   horizon), clear))  # fmt: skip
    if min(_miss(geo, m, fallback, va, horizon), clear) >= best - ESCAPE_TIE:
        return fallback
    u_best, gap = fallback, math.inf
    for c in range(ESCAPE_RATES):
        u = umax * (2.0 * c / (ESCAPE_RATES - 1) - 1.0)
        if (
            min(_miss(geo, m, u, va, horizon), clear) >= best - ESCAPE_TIE
            and abs(u - fallback) < gap
        ):
            u_best, gap = u, abs(u - fallback)
    return u_best


def _choose(la, lb, na, nb, em, m, cls, rate, umax, geo, va, horizon):
    """The filtered turn rate of one UAV from its ``m`` acting pairs (docs/model.md §10).

    ``la + lb u``: each pair's worst-case (V) line; ``na + nb u``: the line the pair is held on,
    its nominal (V₀) line if it is an emergency pair (``em``), else its V line. Conflict only: the
    command ``rate`` projected onto the common safe interval of the V lines (maximin if empty).
    Emergency: the common interval of the held lines (nominal safety), and within it the rate that
    recovers the emergency pairs' worst case the most; the maximin over the held lines if the
    interval is empty, if the worst case is flat on it (varies by less than :data:`FLAT`), or if
    an emergency pair's other is faster than the UAV and no rate in it raises the worst V by
    :data:`FLAT` (``geo[:, 5]``: the pairs' V now; ``geo[:, 3]`` the others' speeds). With an
    emergency pair against a faster other (where the tables' horizon makes no lasting promise)
    and any other acting pair (a second emergency, or a conflict pair), that maximin is only the
    fallback of :func:`_escape` (``geo``,
    ``va``, ``horizon``: the pairs' geometry, the UAV's speed, the tables' horizon).
    """
    if cls == CONFLICT:
        lo, hi = _intersection(la, lb, m, umax)
        if lo <= hi:
            return min(max(rate, lo), hi)
        return _maximin(la, lb, em, m, False, -umax, umax)[0]
    n_em, now, faster = 0, math.inf, False
    for p in range(m):
        if em[p]:
            n_em += 1
            now = min(now, geo[p, 5])
            faster = faster or geo[p, 3] > va
    lo, hi = _intersection(na, nb, m, umax)
    if lo <= hi:
        u, best = _maximin(la, lb, em, m, True, lo, hi)
        worst = min(_envelope(la, lb, em, m, True, lo), _envelope(la, lb, em, m, True, hi))
        if best - worst >= FLAT and (best - now >= FLAT or not faster):
            return u
    # the held lines admit no common rate, or the worst case is flat on them (no escape
    # direction in it), or lost for good against a faster other (no rate raises it: chasing it
    # spends the nominal margin, traced in `intruders`): escape the nominal game, max–min on its
    # lines; against several emergency pairs that one-step max–min can hold a UAV straight
    # between two others closing from both sides, so the escape looks ahead over the horizon
    u = _maximin(na, nb, em, m, False, -umax, umax)[0]
    # one emergency pair against a faster other beside other acting pairs looks ahead too: its
    # max-min is u0* = u_max sign(b0), blind to the others; traced in `intruders` (seed 11,
    # encounter 685), two mates each an emergency against one 42 m/s intruder, its b0 near 0:
    # one flipped +-u_max every step for 0.6 s while the pair of mates closed head-on, lost
    if faster and (n_em >= 2 or m >= 2):
        return _escape(geo, m, va, umax, horizon, u)
    return u


def _lines(tab: SafetyTables, pts: np.ndarray, nominal: bool, dt: float):
    """The lines ``A + B u`` of the first-order predicted value at ``pts`` ``[m, 3]``, on V or
    (``nominal``) on V₀: ``min_d ∇V·(f + g u + h d)`` (NumPy, any control-affine tables)."""
    g = tab.victory.grid
    values = tab.nominal_values if nominal else tab.victory.values
    grads = tab.nominal_gradients if nominal else tab.gradients
    dyn = tab.nominal_dynamics if nominal else tab.dynamics
    v = interpolate(g, values, pts, outside="raise")
    grad = interpolate(g, np.stack(grads, -1), pts, outside="raise")
    gd = dyn.disturbance_jacobian(pts)
    a = (grad * dyn.open_loop(pts)).sum(-1)
    a = a - (np.abs(np.einsum("md,mdw->mw", grad, gd)) * dyn.d_max).sum(-1)
    b = (grad * dyn.control_jacobian(pts)[..., 0]).sum(-1)
    if dt > 0:
        a, b = v + dt * a, dt * b
    return a, b


def _pair_terms(tset: TableSet, pos, psi, nbr, airframe, dt):
    """Per pair (flattened ``[N·k]``): class (-1 no pair or vertically cleared, -2 off table),
    V, and the lines ``(la, lb, na, nb)``: ``la + lb u`` on V, ``na + nb u`` the line the pair is
    held on (on V₀ for an emergency pair, else the V line)."""
    n, k = nbr.shape
    m = n * k
    cls = np.full(m, -1, np.int64)
    val = np.zeros(m)
    lines = tuple(np.zeros(m) for _ in range(4))
    if m == 0:
        return cls, val, lines
    x = relative_states(pos, psi, nbr).reshape(-1, 3)
    flat = nbr.reshape(-1)
    j = np.maximum(flat, 0)
    i = np.repeat(np.arange(n), k)
    t_of = np.where(flat >= 0, tset.pair[airframe[i], airframe[j]], -1)
    dz = np.abs(pos[j, 2] - pos[i, 2])
    la, lb, na, nb = lines
    for t in np.unique(t_of[t_of >= 0]):
        tab = tset.tables[int(t)]
        g = tab.victory.grid
        sel = (t_of == t) & np.isfinite(x).all(axis=1) & (dz < tab.vertical_clearance)
        on_box = (
            (x[:, 0] >= g.lo[0]) & (x[:, 0] <= g.hi[0]) & (x[:, 1] >= g.lo[1])
            & (x[:, 1] <= g.hi[1])
        )  # fmt: skip
        cls[sel & ~on_box] = -2
        inside = np.flatnonzero(sel & on_box)
        if inside.size == 0:
            continue
        pts = x[inside]  # all on the table: the tables are never read off their box
        c_val = interpolate(g, tab.conflict, pts, outside="raise")
        v_val = interpolate(g, tab.victory.values, pts, outside="raise")
        cls[inside] = np.where(v_val < 0, EMERGENCY, np.where(c_val < 0, CONFLICT, FREE))
        val[inside] = v_val
        la[inside], lb[inside] = _lines(tab, pts, False, dt)
        na[inside], nb[inside] = la[inside], lb[inside]
        em = v_val < 0
        if em.any():
            na[inside[em]], nb[inside[em]] = _lines(tab, pts[em], True, dt)
    return cls, val, lines


def stands_on(tables, pos, psi, nbr, on, airframe, prev) -> np.ndarray:
    """The right of way of cooperative pairs (docs/model.md §10): ``[N, k]`` True where UAV i
    leaves its pair with ``j = nbr[i, q]`` to j, which keeps clear.

    That holds when j is filtered too (``on[j]``), its pair table against i has the faster
    evader (j's speed class above i's: ``va > vb``), i is among j's own pairs (a row of ``nbr``),
    j was not in an emergency at the last step (``prev [N]`` the classes then), the pair is
    within j's table's vertical clearance, and j's table reads it in its victory domain:
    ``V_j(x_ji) ≥ 0``, or off j's box (which holds j's whole unavoidable set: free for j, whose
    filter takes the pair up on the box's edge, where V_j > 0). Then j's filter alone keeps the
    pair apart whatever i does (the table's worst case covers i's every command), so i's filter
    need not act on it. Pairs of one speed class stay symmetric (both act)."""
    tset = TableSet.of(tables)
    n, k = nbr.shape
    out = np.zeros((n, k), bool)
    if n == 0 or k == 0:
        return out
    i = np.repeat(np.arange(n), k)
    j = np.maximum(nbr.reshape(-1), 0)
    t_of = np.where(nbr.reshape(-1) >= 0, tset.pair[airframe[j], airframe[i]], -1)
    ok = (t_of >= 0) & on[j] & (np.asarray(prev)[j] < EMERGENCY)
    ok &= (nbr[j] == i[:, None]).any(axis=1)
    xs = _rows_of(pos, psi, j, i)  # x_ji, in j's frame
    flat = out.reshape(-1)
    for t in np.unique(t_of[ok]):
        tab = tset.tables[int(t)]
        g = tab.victory.grid
        sel = ok & (t_of == t) & (float(tab.dynamics.va) > float(tab.dynamics.vb))
        sel &= np.abs(pos[i, 2] - pos[j, 2]) < tab.vertical_clearance
        on_box = (xs[:, 0] >= g.lo[0]) & (xs[:, 0] <= g.hi[0]) & (xs[:, 1] >= g.lo[1])
        on_box &= xs[:, 1] <= g.hi[1]
        flat[sel & ~on_box] = True  # off j's box: free for j, which acts once the pair enters it
        idx = np.flatnonzero(sel & on_box)
        if idx.size:
            flat[idx] = interpolate(g, tab.victory.values, xs[idx], outside="raise") >= 0.0
    return out


def _rows_of(pos, psi, a, b) -> np.ndarray:
    """Air3D states ``[m, 3]`` of the pairs (a[p], b[p]) in a's frame."""
    d = pos[b, :2] - pos[a, :2]
    c, s = np.cos(psi[a]), np.sin(psi[a])
    return np.stack(
        [c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], wrap_angle(psi[b] - psi[a])], -1
    )


def _airframes(tset: TableSet, n: int, airframe) -> np.ndarray:
    if airframe is None:
        if tset.pair.shape[0] != 1:
            raise ValueError("a TableSet of several airframes needs each UAV's airframe index")
        return np.zeros(n, np.int64)
    airframe = np.asarray(airframe, dtype=np.int64)
    if airframe.shape != (n,) or (n and (airframe.min() < 0 or airframe.max() >= len(tset.pair))):
        raise ValueError(f"expected {n} airframe indices in [0, {len(tset.pair)}), got {airframe}")
    return airframe


def hold_direction(dz, gamma, gamma_max, gamma_rate_max, speed, climb, climb_other, radius, dt):
    """The vertical hold of a pair (docs/model.md §10): +1 (climb) or -1 (dive) if the UAV can
    keep the pair vertically apart by turning its path angle away at its full rate, 0 if not.

    ``dz`` = z_other − z_own [m]. The UAV moves away from the other (dives from one above). Its
    path angle reaches the bound ``s·gamma_max`` in ``t_r = (gamma_max − s·gamma)/gamma_rate_max``
    [s]; until then the gap shrinks at most by ``climb_other·t_r`` (the other closing at its full
    climb rate), by ``speed·g²/(2 gamma_rate_max)`` while the UAV still points toward the other
    (g = −s·gamma > 0, since sin γ ≤ γ), and by one step of both at full climb. After it the gap
    cannot shrink if ``climb >= climb_other``. The pair is held if its gap less that loss is still
    at least ``radius``: the collision ball lies inside {|Δz| < R}. Scalars or broadcast arrays."""
    s = np.where(np.asarray(dz) > 0.0, -1.0, 1.0)
    g = -s * gamma
    t_r = (gamma_max + g) / gamma_rate_max
    loss = climb_other * t_r + speed * np.maximum(g, 0.0) ** 2 / (2.0 * gamma_rate_max)
    loss = loss + (climb + climb_other) * dt
    ok = (climb >= climb_other) & (gamma_rate_max > 0.0) & (np.abs(dz) >= radius + loss)
    return np.where(ok, s, 0.0).astype(np.int64)


def filter_rates(
    tables,
    pos: np.ndarray,
    psi: np.ndarray,
    nbr: np.ndarray,
    command: np.ndarray,
    dt: float,
    return_off_table: bool = False,
    airframe: np.ndarray | None = None,
    vertical: tuple | None = None,
    give_way: tuple | None = None,
    speed: np.ndarray | None = None,
):
    """Filter the commanded heading rates ``[N]`` [rad/s] on the pairs in ``nbr`` ``[N, k]``.

    ``tables`` is a :class:`SafetyTables` (one table for every pair) or a :class:`TableSet`, with
    ``airframe`` ``[N]`` each UAV's airframe index: pair (i, j) is read on the table for
    (airframe[i], airframe[j]). Pairs whose relative state lies outside their table's grid are
    free (too far to matter), and so are pairs whose altitudes differ by the table's
    ``vertical_clearance`` or more.

    Per UAV, the lines ``A_p + B_p u`` (the first-order value of each conflict or emergency pair
    after one step of turn rate u) are intersected: with conflict pairs only and a non-empty
    intersection, the command is projected onto it; otherwise (an emergency pair, or no common
    safe rate) the UAV flies :func:`maximin_rate`.

    ``vertical`` = ``(gamma, gamma_max, gamma_rate_max, speed, radius)``, each ``[N]`` (rad, rad,
    rad/s, m/s, m), turns on the vertical hold (3-D runs): a conflict or emergency pair that
    :func:`hold_direction` can keep vertically apart is left out of the lines, and the UAV turns
    its path angle away from it at its full rate, provided every such pair asks the same way
    (otherwise none is held).

    ``give_way`` = ``(on [N], prev [N])``, the UAVs filtered and their classes at the last step,
    turns on the right of way of cooperative pairs: the pairs :func:`stands_on` leaves to the
    faster UAV are free for the slower one.

    ``speed`` ``[N]`` [m/s]: the UAVs' speeds, with which the multi-threat escape of a UAV with two
    emergency pairs or more predicts (None: the tables' speeds).

    Returns:
        ``(rates [N], class [N])``: the filtered rates, and each UAV's class (its worst pair);
        with ``return_off_table``, also ``off_table [N]`` (int64): each UAV's pairs that were free
        only because their relative state lay off the tables' box (vertically cleared pairs are
        not counted); with ``vertical``, last, the path-angle rates ``[N]`` [rad/s] of the held
        UAVs (NaN: not held).
    """
    tset = TableSet.of(tables)
    n, k = nbr.shape
    airframe = _airframes(tset, n, airframe)
    rates = command.astype(float).copy()
    cls = np.zeros(n, dtype=np.int8)
    off = np.zeros(n, dtype=np.int64)
    grate = np.full(n, np.nan)
    if n and k:
        pair_cls, pair_v, lines = _pair_terms(tset, pos, psi, nbr, airframe, dt)
        pair_cls, pair_v = pair_cls.reshape(n, k), pair_v.reshape(n, k)
        if give_way is not None:
            on_all, prev = give_way
            yields = stands_on(tset, pos, psi, nbr, np.asarray(on_all, bool), airframe, prev)
            pair_cls = np.where(yields & (pair_cls >= CONFLICT), FREE, pair_cls)
        la, lb, na, nb = (x.reshape(n, k) for x in lines)
        off = (pair_cls == -2).sum(axis=1).astype(np.int64)
        act = pair_cls >= CONFLICT
        cls = np.where(act, pair_cls, 0).max(axis=1).astype(np.int8)
        rel = relative_states(pos, psi, nbr)
        for i in np.flatnonzero(cls > FREE):  # the oracle may loop over the UAVs that act
            tab = tset.tables[int(tset.pair[airframe[i], airframe[i]])]
            umax = float(tab.dynamics.u_max[0])
            on = act[i].copy()
            if vertical is not None:
                gam, gmax, grm, spd, rad = vertical
                j = nbr[i, on]
                climb = spd * np.sin(gmax)
                hold = hold_direction(
                    pos[j, 2] - pos[i, 2], gam[i], gmax[i], grm[i], spd[i], climb[i], climb[j],
                    np.maximum(rad[i], rad[j]), dt,
                )  # fmt: skip
                dirs = set(np.unique(hold[hold != 0]).tolist())
                if len(dirs) == 1:  # every holdable pair asks the same way: hold them
                    grate[i] = dirs.pop() * grm[i]
                    on[np.flatnonzero(on)[hold != 0]] = False
                    if not on.any():
                        continue  # the rule command stands
            em = pair_cls[i, on] == EMERGENCY
            j = nbr[i, on]
            t_of = tset.pair[airframe[i], airframe[j]]
            ts = [tset.tables[int(t)] for t in t_of]
            vb = np.array([float(t.dynamics.vb) for t in ts])
            geo = np.column_stack([
                rel[i, on],
                vb if speed is None else speed[j],
                [t.victory.radius for t in ts],
                pair_v[i, on] if dt > 0 else np.zeros(j.size),
            ])  # fmt: skip
            va = float(ts[0].dynamics.va) if speed is None else float(speed[i])
            rates[i] = _choose(
                la[i, on], lb[i, on], na[i, on], nb[i, on], em, int(on.sum()),
                EMERGENCY if em.any() else CONFLICT, float(rates[i]), umax, geo, va,
                max(t.victory.horizon for t in ts),
            )  # fmt: skip
    out = (rates, cls, off) if return_off_table else (rates, cls)
    return (*out, grate) if vertical is not None else out


def _compiled(*fns):
    """Compiled twins of plain helpers that call one another: each twin's globals are a copy of
    this module's in which the helpers' names are their twins, so the compiled ``_choose`` calls
    compiled helpers while the plain ones stay the NumPy oracle's."""
    names = dict(globals())
    for fn in fns:
        twin = types.FunctionType(fn.__code__, names, fn.__name__, fn.__defaults__)
        twin.__qualname__ = fn.__qualname__ + "_compiled"
        names[fn.__name__] = jit(inline="always")(twin)
    return names[fns[-1].__name__]


_choose_jit = _compiled(_envelope, _maximin, _intersection, _miss, _escape, _choose)


@jit(inline="always")
def _trilinear(t, ti, ix, iy, ip, fx, fy, fp, n_p):
    ip1 = (ip + 1) % n_p
    c00 = t[ti, ix, iy, ip] * (1 - fp) + t[ti, ix, iy, ip1] * fp
    c01 = t[ti, ix, iy + 1, ip] * (1 - fp) + t[ti, ix, iy + 1, ip1] * fp
    c10 = t[ti, ix + 1, iy, ip] * (1 - fp) + t[ti, ix + 1, iy, ip1] * fp
    c11 = t[ti, ix + 1, iy + 1, ip] * (1 - fp) + t[ti, ix + 1, iy + 1, ip1] * fp
    return (c00 * (1 - fy) + c01 * fy) * (1 - fx) + (c10 * (1 - fy) + c11 * fy) * fx


@jit(inline="always")
def _air3d_line(
    w, gx_tab, gy_tab, gp_tab, t, ix, iy, ip, fx, fy, fp, n_p, va, vb, dmax, va_band, vb_band, cr,
    sr, xr, yr, dt,
):  # fmt: skip
    # air3D: min_d ∇W·f = a + b u (see reach.domain.safe_interval) for the table W of value w at
    # the pair's cell; the speed bands (Air3DBands) are two more disturbances. With dt > 0, the
    # first-order value after one step: w + dt (a + b u)
    gx = _trilinear(gx_tab, t, ix, iy, ip, fx, fy, fp, n_p)
    gy = _trilinear(gy_tab, t, ix, iy, ip, fx, fy, fp, n_p)
    gp = _trilinear(gp_tab, t, ix, iy, ip, fx, fy, fp, n_p)
    a = gx * (vb * cr - va) + gy * vb * sr - abs(gp) * dmax
    a -= va_band * abs(gx) + vb_band * abs(gx * cr + gy * sr)
    b = gx * yr - gy * xr - gp
    if dt > 0.0:
        return w + dt * a, dt * b
    return a, b


@jit(inline="always")
def _hold(dz, gamma, gmax, grm, speed, climb, climb_other, radius, dt):
    """Scalar twin of :func:`hold_direction`."""
    s = -1.0 if dz > 0.0 else 1.0
    g = -s * gamma
    t_r = (gmax + g) / grm if grm > 0.0 else math.inf
    gp = max(g, 0.0)
    loss = climb_other * t_r + (speed * gp * gp / (2.0 * grm) if grm > 0.0 else 0.0)
    loss += (climb + climb_other) * dt
    if climb >= climb_other and grm > 0.0 and abs(dz) >= radius + loss:
        return int(s)
    return 0


@jit(inline="always")
def _stands_on(
    i, j, pos, psi, nbr_a, nbr_b, on, airframe, pair, lo, step, v_tab, va, vb, z_clear, prev
):  # fmt: skip
    """Scalar twin of :func:`stands_on` for the pair (i, j)."""
    if not on[j] or prev[j] >= EMERGENCY:
        return False
    t = pair[airframe[j], airframe[i]]
    if t < 0 or va[t] <= vb[t] or abs(pos[i, 2] - pos[j, 2]) >= z_clear[t]:
        return False
    listed = False
    for q in range(nbr_a.shape[1]):
        listed = listed or nbr_a[j, q] == i
    for q in range(nbr_b.shape[1]):
        listed = listed or nbr_b[j, q] == i
    if not listed:
        return False
    n_x, n_y, n_p = v_tab.shape[1], v_tab.shape[2], v_tab.shape[3]
    cj, sj = math.cos(psi[j]), math.sin(psi[j])
    dx, dy = pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1]
    xr, yr = cj * dx + sj * dy, -sj * dx + cj * dy
    pr = (psi[i] - psi[j]) % (2.0 * math.pi)
    sx, sy = (xr - lo[t, 0]) / step[t, 0], (yr - lo[t, 1]) / step[t, 1]
    if not (0.0 <= sx <= n_x - 1 and 0.0 <= sy <= n_y - 1):
        return True  # off j's box: free for j, which acts once the pair enters it
    ix, iy = min(int(sx), n_x - 2), min(int(sy), n_y - 2)
    sp = ((pr - lo[t, 2]) / step[t, 2]) % n_p
    ip = min(int(sp), n_p - 1)
    return _trilinear(v_tab, t, ix, iy, ip, sx - ix, sy - iy, sp - ip, n_p) >= 0.0


@kernel
def _air3d_filter(
    pos, psi, nbr_a, nbr_b, on, airframe, gain, dpsi, rate_max, dt, pair, lo, step, v_tab, c_tab,
    gx_tab, gy_tab, gp_tab, va, vb, umax, dmax, z_clear, n_tab, nx_tab, ny_tab, np_tab, dmax_n,
    va_band, vb_band, r_tab, t_tab, line_a, line_b, held_a, held_b, em, geo, vel, vert, gamma, gmax,
    grm, speed, rc, hold, give, prev, out_rates, out_cls, out_off, out_grate,
):  # fmt: skip
    # pairs are the rows of nbr_a then nbr_b (mates, then threats); pair (i, j) is read on table
    # pair[airframe[i], airframe[j]]. A UAV with on[i] False is not filtered (rate NaN, class
    # free); its command is gain * dpsi saturated at rate_max. out_off[i] counts its pairs that
    # are free only because they lie off the table. line_*, held_*, em, hold [N, ka + kb]:
    # scratch. With vert, the vertical hold (hold_direction): out_grate[i] is the path-angle rate
    # of a held UAV (NaN: not held). With give, the right of way (stands_on; prev [N] the
    # classes of the last step). geo [N, ka + kb, 6]: scratch, each acting pair's geometry for the
    # multi-threat escape; vel [N] the UAVs' speeds (NaN: the tables' speeds).
    n_x, n_y, n_p = v_tab.shape[1], v_tab.shape[2], v_tab.shape[3]
    two_pi = 2.0 * math.pi
    ka, kb = nbr_a.shape[1], nbr_b.shape[1]
    for i in prange(pos.shape[0]):
        out_grate[i] = math.nan
        if not on[i]:
            out_rates[i], out_cls[i], out_off[i] = math.nan, 0, 0
            continue
        cls, m, off = 0, 0, 0
        u_i, va_i, h_i = 0.0, 0.0, 0.0
        ci, si = math.cos(psi[i]), math.sin(psi[i])
        for q in range(ka + kb):
            j = nbr_a[i, q] if q < ka else nbr_b[i, q - ka]
            if j < 0:
                continue
            t = pair[airframe[i], airframe[j]]
            if t < 0 or abs(pos[j, 2] - pos[i, 2]) >= z_clear[t]:
                continue  # not filtered, or vertically separated
            dx, dy = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1]
            xr, yr = ci * dx + si * dy, -si * dx + ci * dy
            pr = (psi[j] - psi[i]) % two_pi
            sx, sy = (xr - lo[t, 0]) / step[t, 0], (yr - lo[t, 1]) / step[t, 1]
            if not (0.0 <= sx <= n_x - 1 and 0.0 <= sy <= n_y - 1):
                off += 1
                continue  # off the table: too far to matter (free, counted)
            ix, iy = min(int(sx), n_x - 2), min(int(sy), n_y - 2)
            sp = ((pr - lo[t, 2]) / step[t, 2]) % n_p
            ip = min(int(sp), n_p - 1)
            fx, fy, fp = sx - ix, sy - iy, sp - ip
            v = _trilinear(v_tab, t, ix, iy, ip, fx, fy, fp, n_p)
            c = _trilinear(c_tab, t, ix, iy, ip, fx, fy, fp, n_p)
            if c >= 0.0 and v >= 0.0:
                continue  # free pair
            if give and _stands_on(
                i, j, pos, psi, nbr_a, nbr_b, on, airframe, pair, lo, step, v_tab, va, vb,
                z_clear, prev,
            ):  # fmt: skip
                continue  # the faster UAV keeps clear: this one stands on
            # the pair's line on V, and (an emergency pair) the line it is held on, on V₀
            cr, sr = math.cos(pr), math.sin(pr)
            a, b = _air3d_line(
                v, gx_tab, gy_tab, gp_tab, t, ix, iy, ip, fx, fy, fp, n_p, va[t], vb[t], dmax[t],
                va_band[t], vb_band[t], cr, sr, xr, yr, dt,
            )  # fmt: skip
            line_a[i, m], line_b[i, m] = a, b
            em[i, m] = v < 0.0
            if v < 0.0:
                w = _trilinear(n_tab, t, ix, iy, ip, fx, fy, fp, n_p)
                a, b = _air3d_line(
                    w, nx_tab, ny_tab, np_tab, t, ix, iy, ip, fx, fy, fp, n_p, va[t], vb[t],
                    dmax_n[t], va_band[t], vb_band[t], cr, sr, xr, yr, dt,
                )  # fmt: skip
            held_a[i, m], held_b[i, m] = a, b
            geo[i, m, 0], geo[i, m, 1], geo[i, m, 2] = xr, yr, pr
            geo[i, m, 3] = vel[j] if vel[j] == vel[j] else vb[t]
            geo[i, m, 4] = r_tab[t]
            geo[i, m, 5] = v if dt > 0.0 else 0.0
            va_i = vel[i] if vel[i] == vel[i] else va[t]
            h_i = max(h_i, t_tab[t])
            hold[i, m] = 0
            if vert:
                hold[i, m] = _hold(
                    pos[j, 2] - pos[i, 2], gamma[i], gmax[i], grm[i], speed[i],
                    speed[i] * math.sin(gmax[i]), speed[j] * math.sin(gmax[j]), max(rc[i], rc[j]),
                    dt,
                )  # fmt: skip
            m += 1
            u_i = umax[t]
            cls = max(cls, EMERGENCY if v < 0.0 else CONFLICT)
        out_cls[i] = cls
        out_off[i] = off
        rate = min(max(gain[i] * dpsi[i], -rate_max[i]), rate_max[i])
        if cls > 0 and vert:
            up, down = False, False
            for q in range(m):
                up = up or hold[i, q] > 0
                down = down or hold[i, q] < 0
            if up != down:  # every holdable pair asks the same way: hold them, keep the rest
                out_grate[i] = grm[i] if up else -grm[i]
                kept, cls = 0, CONFLICT
                for q in range(m):
                    if hold[i, q] == 0:
                        line_a[i, kept], line_b[i, kept] = line_a[i, q], line_b[i, q]
                        held_a[i, kept], held_b[i, kept] = held_a[i, q], held_b[i, q]
                        em[i, kept] = em[i, q]
                        for c in range(6):
                            geo[i, kept, c] = geo[i, q, c]
                        if em[i, q]:
                            cls = EMERGENCY
                        kept += 1
                m = kept
        if cls > 0 and m > 0:
            rate = _choose_jit(
                line_a[i], line_b[i], held_a[i], held_b[i], em[i], m, cls, rate, u_i, geo[i], va_i,
                h_i,
            )  # fmt: skip
        out_rates[i] = rate


def filter_rates_air3d(tables, pos, psi, nbr, command, dt, return_off_table=False, airframe=None):
    """Compiled :func:`filter_rates` for air3D tables (the same classification and projection)."""
    n = pos.shape[0]
    out = filter_commands(
        tables, pos, psi, nbr, np.full((n, 0), -1, np.int64), np.ones(n, np.bool_),
        np.ones(n), command, np.full(n, np.inf), dt, airframe,
    )  # fmt: skip
    return out if return_off_table else out[:2]


def filter_commands(
    tables, pos, psi, mates, threats, on, gain, dpsi, rate_max, dt, airframe=None, vertical=None,
    prev=None, speed=None,
):  # fmt: skip
    """The decision layer as one compiled call, for the simulator: UAV i's command
    ``clip(gain·dpsi, ±rate_max)`` [rad/s] is filtered on its pairs ``mates`` ``[N, k]`` and
    ``threats`` ``[N, k']`` if ``on[i]``, each pair on the table of its two airframes
    (``airframe`` ``[N]``, see :func:`filter_rates`).

    Returns:
        ``(rates [N], class [N], off_table [N])``: the filtered rates (NaN where ``on`` is False:
        not filtered), each UAV's class, and the number of its pairs that were free only because
        they lay off the tables' box (int64, 0 where ``on`` is False); with ``vertical`` (see
        :func:`filter_rates`), last, the held UAVs' path-angle rates ``[N]`` (NaN: not held).
        :func:`filter_commands_reference` is its NumPy oracle.

    ``prev`` ``[N]``, the classes of the last step, turns on the right of way of cooperative
    pairs (:func:`stands_on`); None (the first step): every pair acts. ``speed`` ``[N]`` [m/s], the
    UAVs' speeds, is what the multi-threat escape predicts with (None: the tables' speeds).
    """
    tset = TableSet.of(tables)
    n = pos.shape[0]
    airframe = _airframes(tset, n, airframe)
    rates, cls, off = np.empty(n), np.empty(n, dtype=np.int8), np.empty(n, dtype=np.int64)
    grate = np.empty(n)
    width = max(1, mates.shape[1] + threats.shape[1])
    scratch = [np.empty((n, width)) for _ in range(4)] + [np.empty((n, width), np.bool_)]
    scratch += [np.empty((n, width, 6)), _speeds(speed, n)]
    if vertical is None:
        zero = np.zeros(n)
        vert = (False, zero, zero, zero, zero, zero)
    else:
        vert = (True, *(np.ascontiguousarray(v, dtype=float) for v in vertical))
    give = prev is not None
    prev = np.zeros(n, np.int8) if prev is None else np.ascontiguousarray(prev, dtype=np.int8)
    _air3d_filter(
        pos, psi, mates, threats, on, airframe, gain, dpsi, rate_max, float(dt),
        *tset.kernel_terms, *scratch, *vert, np.empty((n, width), np.int64), give, prev, rates,
        cls, off, grate,
    )  # fmt: skip
    return (rates, cls, off) if vertical is None else (rates, cls, off, grate)


def _speeds(speed, n: int) -> np.ndarray:
    if speed is None:
        return np.full(n, np.nan)
    return np.ascontiguousarray(speed, dtype=float)


def filter_commands_reference(
    tables, pos, psi, mates, threats, on, gain, dpsi, rate_max, dt, airframe=None, vertical=None,
    prev=None, speed=None,
):  # fmt: skip
    """NumPy oracle of :func:`filter_commands` (through :func:`filter_rates`)."""
    command = np.clip(gain * dpsi, -rate_max, rate_max)
    pairs = np.where(on[:, None], np.concatenate([mates, threats], axis=1), -1)
    out = filter_rates(
        tables, pos, psi, pairs, command, dt, return_off_table=True, airframe=airframe,
        vertical=vertical, give_way=None if prev is None else (on, prev), speed=speed,
    )  # fmt: skip
    rates, cls, off = out[:3]
    if vertical is None:
        return np.where(on, rates, np.nan), cls, off
    return np.where(on, rates, np.nan), cls, off, np.where(on, out[3], np.nan)
