"""A UAV pair's security domain (``swarmguard domain``): the unavoidable set (victory domain), the
conflict sets with the UAV flying straight and with both flying straight, their volumes in the box,
and the safe turn-rate interval across the UAV's track.

The box is ``[-1.2 R, 4 R] x [-2 R, 2 R] x [0, 2π)`` in the UAV's frame (R the collision radius);
the safe interval is sampled 2.4 R ahead of the UAV, the other flying head-on.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..reach import Air3D, Grid, safe_interval, straight_line_conflict
from ..reach.cache import cached_conflict, cached_domain

__all__ = ["MIN_GRID", "Domain", "compute", "domain_grid", "solver_rate"]

#: the coarsest grid the solver's stencils take
MIN_GRID = 11


@dataclass
class Domain:
    """What :func:`compute` found.

    Attributes:
        grid: the air3D grid; dynamics: the pair's dynamics; radius: R [m].
        values: set name -> value function on the grid (negative inside the set).
        rows: one ``{"set", "volume_fraction"}`` per set.
        line: ``(ys, lo, hi, empty)``, the safe interval [rad/s] at the positions ``ys`` across the
            track; ``label`` names that line.
        cache_hit: both solved tables (victory domain and conflict) came from the cache;
            wall_time_s: the time it all took.
    """

    grid: Grid
    dynamics: Air3D
    radius: float
    values: dict[str, np.ndarray]
    rows: list[dict]
    line: tuple
    label: str
    cache_hit: bool
    wall_time_s: float


def domain_grid(radius: float, n: int) -> Grid:
    """The n³ box around a collision disc of radius ``radius``."""
    r = radius
    return Grid.from_bounds(
        [-1.2 * r, -2.0 * r, 0.0], [4.0 * r, 2.0 * r, 2 * np.pi], (n,) * 3, (False, False, True)
    )


def solver_rate(dynamics: Air3D, radius: float, n: int) -> float:
    """The HJI solver's CFL rate Σ_d α_d / Δx_d [1/s] on :func:`domain_grid` ``(radius, n)``, for
    the budget, without building the n³ grid: each axis's largest α (the bound on |∂H/∂p_d|) over
    a coarse grid of the same box, which holds its corners, over the n³ grid's spacing. The
    solver takes the largest sum over the nodes; this sum of the largest terms is at least that,
    up to where the coarse heading axis samples sin and cos (a few per cent)."""
    coarse = domain_grid(radius, MIN_GRID)
    alpha = dynamics.partial_max(coarse.states).reshape(-1, coarse.ndim).max(axis=0)
    return float((alpha / domain_grid(radius, n).spacing).sum())


def compute(
    speed_a: float,
    speed_b: float,
    turn_a: float,
    turn_b: float,
    radius: float,
    horizon: float,
    n: int,
    preset: str = "medium",
    dt: float = 0.1,
    progress: Callable[[float, float], None] | None = None,
) -> Domain:
    """The security domain of the pair on an n³ grid; ``progress(tau, horizon)`` while solving.

    The victory domain and the conflict set C are taken from (or stored in) the cache; the
    closed-form both-straight set is computed.
    """
    grid = domain_grid(radius, n)
    dyn = Air3D(va=speed_a, vb=speed_b, u_bound=turn_a, d_bound=turn_b)
    t0 = time.perf_counter()
    dom, dom_hit = cached_domain(grid, dyn, radius, horizon, preset, progress=progress)
    conf, conf_hit = cached_conflict(grid, dyn, radius, horizon, preset, progress=progress)
    hit = dom_hit and conf_hit
    nominal = straight_line_conflict(grid, dyn, radius, horizon)
    wall = time.perf_counter() - t0
    ys = np.linspace(grid.lo[1], grid.hi[1], 200)
    pts = np.c_[np.full_like(ys, 2.4 * radius), ys, np.full_like(ys, np.pi)]
    lo, hi, empty, _, _ = safe_interval(dom, dyn, pts, dt)
    values = {
        "unavoidable": dom.values,
        "conflict (UAV straight)": conf,
        "conflict (both straight)": nominal,
    }
    rows = [{"set": k, "volume_fraction": float((v < 0).mean())} for k, v in values.items()]
    label = f"y_r of a head-on other UAV {2.4 * radius:g} m ahead (relative heading 180°) [m]"
    return Domain(grid, dyn, radius, values, rows, (ys, lo, hi, empty), label, hit, wall)
