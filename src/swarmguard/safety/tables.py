"""Which pair tables the decision layer needs, built once and cached on disk.

:class:`TableSpec` names the pair of airframes a table is for (plain numbers: this module knows
nothing of scenario files); :func:`pair_tables` sizes the grid, inflates the collision radius, and
loads or computes the victory domain V, the no-manoeuvre conflict table C and the nominal
victory domain V₀ (the other holds its course) through ``reach.cache``. All three are cached: a
warm cache solves nothing. :func:`table_set` gathers
the tables of every (UAV airframe, other airframe) pair of a run into one
:class:`~swarmguard.safety.filter.TableSet`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..reach.cache import cached_conflict, cached_domain, writable
from ..reach.grid import Grid
from ..reach.systems.air3d import Air3D, Air3DBands
from .filter import SafetyTables, TableSet, vertical_clearance

__all__ = [
    "TableSpec",
    "classed",
    "pair_tables",
    "speed_class",
    "table_grid",
    "table_radius",
    "table_set",
]


@dataclass(frozen=True)
class TableSpec:
    """The pair game a table set is solved for (SI units).

    Attributes:
        va, ua: the filtering UAV's speed [m/s] and turn-rate bound [rad/s].
        vb, ub: the other UAV's speed and turn-rate bound.
        radius: the collision radius R [m], before inflation.
        n: grid points per axis; preset: the solver's accuracy preset.
        margin: the radius inflation asked for [m]; the tables use at least one cell's diagonal.
        climb: the filtering UAV's largest vertical speed V sin γmax [m/s]; None for planar runs.
        climb_b: the other's (None: the same as ``climb``).
        box_scale: how much the box's reach ahead, behind and to the side is grown from
            :func:`_box`'s first guess (set by :func:`pair_tables` until the unavoidable set lies
            inside the box).
        nominal: also solve the pair's game against an other that holds its course (d_max = 0),
            read for the pairs the worst case has lost (``SafetyTables.nominal``).
        va_band, vb_band: the speeds are known only to ``va ± va_band``, ``vb ± vb_band`` [m/s]
            (a speed class, :func:`speed_class`): the tables are solved on
            :class:`~swarmguard.reach.systems.air3d.Air3DBands`, conservative for every speed pair
            inside the bands.
    """

    va: float
    ua: float
    vb: float
    ub: float
    radius: float
    n: int = 41
    preset: str = "medium"
    margin: float = 2.0
    climb: float | None = None
    climb_b: float | None = None
    box_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    nominal: bool = True
    va_band: float = 0.0
    vb_band: float = 0.0

    @property
    def horizon(self) -> float:
        """Half a full turn of the UAV [s]."""
        return math.pi / max(self.ua, 1e-6)


def speed_class(speed: float, width: float) -> tuple[float, float]:
    """The class of ``speed`` [m/s] among geometric classes of relative ``width`` (> 0):
    ``[(1 + width)^k, (1 + width)^(k+1))`` holds it. Returns ``(mid, half-width)`` [m/s]."""
    if not (speed > 0 and width > 0):
        raise ValueError(f"expected speed > 0 and width > 0, got {speed}, {width}")
    q = math.log1p(width)
    k = math.floor(math.log(speed) / q)
    lo, hi = math.exp(k * q), math.exp((k + 1) * q)
    if speed < lo:  # round-off at a class edge
        lo, hi = math.exp((k - 1) * q), lo
    elif speed >= hi:
        lo, hi = hi, math.exp((k + 2) * q)
    return 0.5 * (lo + hi), 0.5 * (hi - lo)


#: the steps a classed spec rounds the turn-rate bounds [rad/s] and climb rates [m/s] to
TURN_STEP, CLIMB_STEP = 0.05, 0.5


def classed(spec: TableSpec, width: float) -> TableSpec:
    """A conservative spec of the class of ``spec``: both speeds replaced by their speed class
    (:func:`speed_class`, as bands), the UAV's turn-rate bound rounded down and the other's up (to
    :data:`TURN_STEP`), both climbs rounded up (to :data:`CLIMB_STEP`). Every pair of airframes in
    the class is then covered by one table: the UAV is no faster to turn, the other no slower, the
    speeds anywhere in their bands, and the vertical clearance no smaller. ``width = 0``: ``spec``.
    """
    if width == 0:
        return spec
    va, va_band = speed_class(spec.va, width)
    vb, vb_band = speed_class(spec.vb, width)
    ua = TURN_STEP * math.floor(spec.ua / TURN_STEP) if spec.ua >= TURN_STEP else spec.ua
    ub = TURN_STEP * math.ceil(spec.ub / TURN_STEP)

    def up(c):
        return None if c is None else CLIMB_STEP * math.ceil(c / CLIMB_STEP)

    return replace(spec, va=va, vb=vb, ua=ua, ub=ub, va_band=va_band, vb_band=vb_band,
                   climb=up(spec.climb), climb_b=up(spec.climb_b))  # fmt: skip


def _box(spec: TableSpec) -> tuple[float, float, float]:
    """How far the box reaches ahead, behind and to the side of the collision disc [m].

    The first guess holds the unavoidable set with room to spare for near-equal airframes: the set
    reaches about 2.4 turn radii ahead, 0.8 to the side and 0.1 behind (docs/model.md §10). A
    faster other reaches further behind and to the side; :func:`pair_tables` then grows the faces
    the set touches (``spec.box_scale``). Every reach is capped by how far the pair can close
    within the horizon, ``(va + vb) T``: no state beyond it can be caught in time.
    """
    va, vb = spec.va + spec.va_band, spec.vb + spec.vb_band  # the fastest in the bands
    reach_len = (va + vb) * spec.horizon
    rho = max(va / max(spec.ua, 1e-6), vb / max(spec.ub, 1e-6))  # larger turn radius
    sa, sb, ss = spec.box_scale
    ahead = min(reach_len, 3.5 * rho * sa)
    behind = min(reach_len, min(0.25 * reach_len, 0.75 * rho) * sb)
    return ahead, behind, min(reach_len, min(0.6 * reach_len, 1.5 * rho) * ss)


def table_grid(spec: TableSpec, r: float) -> Grid:
    """The air3D grid of a table for the inflated radius ``r`` [m]."""
    ahead, behind, side = _box(spec)
    lo, hi = [-r - behind, -r - side, 0.0], [r + ahead, r + side, 2.0 * math.pi]
    return Grid.from_bounds(lo, hi, (spec.n,) * 3, (False, False, True))


def _cell(grid: Grid) -> float:
    return float(np.hypot(*grid.spacing[:2]))


def _above(base: float, gap: float) -> float:
    """The smallest float r with ``r - base >= gap`` as computed in floating point."""
    r = base + gap
    while r - base < gap:
        r = math.nextafter(r, math.inf)
    return r


def table_radius(spec: TableSpec) -> float:
    """The tables' collision radius r [m]: ``R + max(margin, cell)``, with ``cell`` the diagonal
    of one cell in the plane of the grid that r itself sizes. A filter on a grid is accurate only
    to about a cell (docs/model.md §10), so ``r − R`` is never below the final grid's cell.

    The cell grows with r (the box holds the collision disc), so r is the fixed point of
    ``r = R + max(margin, cell(r))``, reached from below; the map contracts (its slope is about
    2√2/(n − 1)), so a few iterations suffice.
    """
    want = spec.margin
    for _ in range(200):
        r = _above(spec.radius, want)
        cell = _cell(table_grid(spec, r))
        if r - spec.radius >= cell:
            return r
        want = max(spec.margin, cell * (1.0 + 1e-9))
    raise RuntimeError(f"table radius did not settle for {spec}")  # unreachable for n >= 11


#: how much a face of the box grows when the unavoidable set touches it, and at most how often
GROW, MAX_GROW = 1.6, 8


def pair_tables(
    spec: TableSpec, cache_dir: Path | None = None, progress=None, store: bool | None = None
) -> SafetyTables:
    """The decision layer's tables for ``spec``, from the cache (computed and stored if missing).

    The box must hold the unavoidable set: a pair off the box is free, so a box that cut the set
    would free pairs that can already be caught. After each solve, every face of the box (ahead,
    behind, the sides) on which V ≤ 0 somewhere is grown by :data:`GROW` (up to the cap of
    :func:`_box`) and the tables are solved again; each attempt is cached, so a warm cache only
    loads them. ``progress(tau, horizon)`` is called by the solver while a table is computed.
    """
    if store is None:
        store = writable(cache_dir)
    for _ in range(MAX_GROW):
        tables = _solve(spec, cache_dir, progress, store)
        v = tables.victory.values
        touch = (v[-1].min() <= 0.0, v[0].min() <= 0.0, min(v[:, 0].min(), v[:, -1].min()) <= 0.0)
        caps = _box(spec), _box(replace(spec, box_scale=tuple(GROW * x for x in spec.box_scale)))
        grow = [t and b > a for t, a, b in zip(touch, *caps, strict=True)]
        if not any(grow):
            return tables
        spec = replace(
            spec,
            box_scale=tuple(
                x * (GROW if g else 1.0) for x, g in zip(spec.box_scale, grow, strict=True)
            ),
        )
    return tables


def _solve(spec: TableSpec, cache_dir: Path | None, progress, store: bool) -> SafetyTables:
    r = table_radius(spec)
    grid = table_grid(spec, r)
    game = dict(va=spec.va, vb=spec.vb, u_bound=spec.ua, d_bound=max(spec.ub, 1e-9))
    if spec.va_band > 0 or spec.vb_band > 0:
        dyn = Air3DBands(**game, va_band=spec.va_band, vb_band=spec.vb_band)
    else:
        dyn = Air3D(**game)
    dom, _ = cached_domain(grid, dyn, r, spec.horizon, spec.preset, cache_dir=cache_dir,
                           progress=progress, store=store)  # fmt: skip
    table_c, _ = cached_conflict(grid, dyn, r, spec.horizon, spec.preset, cache_dir=cache_dir,
                                 progress=progress, store=store)  # fmt: skip
    nominal = None
    if spec.nominal:  # the same game against an other that holds its course
        nominal, _ = cached_domain(grid, replace(dyn, d_bound=0.0), r, spec.horizon, spec.preset,
                                   cache_dir=cache_dir, progress=progress, store=store)  # fmt: skip
    clear = math.inf  # planar: every pair shares one altitude
    if spec.climb is not None:
        other = spec.climb if spec.climb_b is None else spec.climb_b
        clear = vertical_clearance(r, spec.climb, other, dom.horizon)
    return SafetyTables(dom, table_c, dyn, vertical_clearance=clear, nominal=nominal)


def table_set(
    specs: dict[tuple[int, int], TableSpec],
    n_airframes: int,
    labels: tuple = (),
    cache_dir: Path | None = None,
    progress=None,
) -> TableSet:
    """The tables of every pair of airframes in ``specs`` (``(a, b)`` → the spec for a UAV of
    airframe ``a`` against one of airframe ``b``), each distinct spec solved or loaded once. A
    filtering airframe needs a spec against every airframe of the run; pairs without a spec are
    not filtered (-1 in ``TableSet.pair``)."""
    pair = np.full((n_airframes, n_airframes), -1, np.int64)
    distinct: dict[TableSpec, int] = {}
    for (a, b), spec in sorted(specs.items()):
        pair[a, b] = distinct.setdefault(spec, len(distinct))
    store = writable(cache_dir)  # asked once: one warning for a cache that cannot be written
    tables = tuple(pair_tables(s, cache_dir, progress, store) for s in distinct)
    return TableSet(tables, pair, tuple(labels))
