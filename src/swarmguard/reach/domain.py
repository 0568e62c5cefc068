"""The cognitive security domain of a UAV pair (seed §3.3, eqs 35–37; §4.2, eqs 38–46).

On a relative-state grid, with the collision region C = {‖(x_r, y_r)‖ < R}:

- **unavoidable set** (set (1) of §3.3): states from which, whatever the UAV does, the other can force
  the pair into C within T. It is the backward reachable tube with the UAV maximising and the other
  minimising: :func:`unavoidable`.
- **conflict set** (set (2)): states from which, without any manoeuvre of the UAV, the pair may reach
  C before T. ``worst=True`` lets the other do its worst (:func:`conflict`); ``worst=False`` is the
  nominal version, both flying straight, which has a closed form for air3D
  (:func:`swarmguard.reach.systems.air3d.straight_line_conflict`).
- **victory domain** of the UAV (§4.2): the complement of the unavoidable set. Grown in T until it
  stops changing, it is the discriminating kernel: :func:`victory_domain`.
- **safe control set** at a state (eqs 45–46): {u : min_d ∇V·f(x, u, d) ≥ 0}, an interval of turn
  rates for a scalar control (:func:`safe_interval`), and the optimal evasive control
  ``u* = argmax_u min_d ∇V·f``.

Value functions are negative inside their set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dynamics import ControlAffineDynamics
from .grid import Grid
from .interpolate import gradient, interpolate
from .solver import SolverSettings, backward_reachable_tube

__all__ = [
    "Domain",
    "collision_region",
    "conflict",
    "safe_interval",
    "unavoidable",
    "victory_domain",
]


def collision_region(grid: Grid, radius: float) -> np.ndarray:
    """Signed distance to the collision disc in the first two dimensions: ``‖(x, y)‖ − R``."""
    x = grid.states
    return np.hypot(x[..., 0], x[..., 1]) - radius


def unavoidable(grid, dynamics, radius, horizon, settings="high", progress=None) -> np.ndarray:
    """Value function of the unavoidable set over ``[0, horizon]`` (negative inside)."""
    target = collision_region(grid, radius)
    return backward_reachable_tube(grid, dynamics, target, horizon, settings, progress=progress)[1][
        0
    ]


def conflict(
    grid, dynamics: ControlAffineDynamics, radius, horizon, settings="high", progress=None
) -> np.ndarray:
    """Value function of the no-manoeuvre conflict set: the UAV flies on (its control held at zero,
    ``dynamics.no_manoeuvre()``), the other does its worst (negative inside)."""
    straight = dynamics.no_manoeuvre()
    target = collision_region(grid, radius)
    return backward_reachable_tube(grid, straight, target, horizon, settings, progress=progress)[1][
        0
    ]


@dataclass(frozen=True, eq=False)
class Domain:
    """A victory domain: the value function V (≥ 0 inside the victory domain), the collision radius
    it was built for, its horizon and whether it converged (the discriminating kernel)."""

    grid: Grid
    values: np.ndarray
    radius: float
    horizon: float
    converged: bool
    volumes: tuple[float, ...]


def victory_domain(
    grid: Grid,
    dynamics: ControlAffineDynamics,
    radius: float,
    horizon: float,
    grow_until_converged: bool = False,
    tol: float = 1e-3,
    max_horizon: float = 30.0,
    settings: SolverSettings | str = "high",
    progress=None,
) -> Domain:
    """The UAV's victory domain {V ≥ 0} for ``horizon``; with ``grow_until_converged``, the horizon
    is extended in steps of ``horizon`` until the unavoidable set's volume fraction changes by less
    than ``tol`` (or ``max_horizon``): the discriminating kernel."""
    target = collision_region(grid, radius)
    if not grow_until_converged:
        v = backward_reachable_tube(grid, dynamics, target, horizon, settings, progress=progress)[
            1
        ][0]
        return Domain(grid, v, float(radius), horizon, False, (float((v < 0).mean()),))
    times = np.arange(horizon, max_horizon + 1e-9, horizon)
    _, vs = backward_reachable_tube(
        grid, dynamics, target, float(times[-1]), settings, times=times, progress=progress
    )
    volumes = [float((v < 0).mean()) for v in vs]
    for k in range(1, len(times)):
        if abs(volumes[k] - volumes[k - 1]) < tol:
            return Domain(
                grid, vs[k], float(radius), float(times[k]), True, tuple(volumes[: k + 1])
            )
    return Domain(grid, vs[-1], float(radius), float(times[-1]), False, tuple(volumes))


def safe_interval(
    domain: Domain,
    dynamics: ControlAffineDynamics,
    states: np.ndarray,
    dt: float = 0.0,
    outside: str = "raise",
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Safe controls and the optimal evasive control at ``states`` ``[M, D]`` (scalar control).

    With p = ∇V(x), min_d ∇V·f = a + b u, where ``a = p·f − |p·G_d| d_max`` and ``b = p·G_u``. A
    control is safe when one control period ``dt`` of it, against the worst disturbance, keeps V
    non-negative to first order: ``V + dt (a + b u) ≥ 0``. With ``dt = 0`` this is the boundary
    condition ``a + b u ≥ 0`` of eqs (45)–(46). Far inside the victory domain (large V) every
    control is safe: the filter is least restrictive.

    States off the table's box are refused (``outside="raise"``, a ValueError): the table says
    nothing there. ``outside="clamp"`` evaluates them at the nearest point of the box, and
    ``"nan"`` gives NaN values (such a state then has ``empty`` False and the full interval:
    check ``value`` for NaN). See :func:`reach.interpolate.interpolate`.

    Returns:
        ``(lo, hi, empty, u_star, value)``, each ``[M]``. ``[lo, hi]`` is the safe interval within
        ``[−u_max, u_max]``. ``empty`` marks states where no control is safe (inside, or on the
        boundary of, the unavoidable set). ``u_star`` maximises a + b u. ``value`` is V.
    """
    if dynamics.u_max.shape != (1,):
        raise ValueError(f"expected a scalar control, got u_max of shape {dynamics.u_max.shape}")
    if dt < 0:
        raise ValueError(f"expected dt >= 0, got {dt}")
    pts = np.atleast_2d(np.asarray(states, dtype=float))
    grad = interpolate(domain.grid, gradient(domain.grid, domain.values), pts, outside)
    value = interpolate(domain.grid, domain.values, pts, outside)
    f = dynamics.open_loop(pts)
    gu = dynamics.control_jacobian(pts)[..., 0]
    gd = dynamics.disturbance_jacobian(pts)
    a = (grad * f).sum(-1) - (np.abs(np.einsum("md,mdw->mw", grad, gd)) * dynamics.d_max).sum(-1)
    b = (grad * gu).sum(-1)
    if dt > 0:
        a, b = value + dt * a, dt * b
    umax = float(dynamics.u_max[0])
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.where(b != 0, -a / np.where(b != 0, b, 1.0), 0.0)
    lo = np.where(b > 0, root, -umax)
    hi = np.where(b < 0, root, umax)
    empty = (value < 0) | (lo > umax) | (hi < -umax) | (lo > hi) | ((b == 0) & (a < 0))
    lo, hi = np.clip(lo, -umax, umax), np.clip(hi, -umax, umax)
    u_star = np.where(b >= 0, umax, -umax)
    return lo, hi, empty, u_star, value
