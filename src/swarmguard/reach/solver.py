"""Time-dependent HJI solve for backward reachable tubes (Mitchell, Bayen & Tomlin 2005).

With ``l(x) < 0`` on the target set (here: the collision region), the tube value V(x, τ) after a
time-to-go τ solves

    ∂V/∂τ = H(x, ∇V),   V(x, 0) = l(x),   then V ← min(V, V_previous) after every step

with ``H = max_u min_d ∇V·f`` for an avoiding control (``ControlAffineDynamics.hamiltonian``).
{x : V(x, T) < 0} is the set from which, whatever the UAV does, the other can force a collision
within T. Space: one-sided derivatives from ``settings.scheme`` and a Lax–Friedrichs numerical
Hamiltonian; time: a TVD Runge–Kutta integrator under a CFL condition.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .dynamics import ControlAffineDynamics
from .grid import Grid
from .schemes import DERIVATIVES, FUSED, INTEGRATORS, lax_friedrichs_compiled, one_sided

__all__ = ["PRESETS", "SolverSettings", "backward_reachable_tube"]


@dataclass(frozen=True)
class SolverSettings:
    """Numerical scheme: spatial derivatives, time integrator, CFL number."""

    scheme: str = "weno5"
    integrator: str = "rk3"
    cfl: float = 0.75

    def __post_init__(self) -> None:
        if self.scheme not in DERIVATIVES:
            raise ValueError(f"expected scheme in {sorted(DERIVATIVES)}, got {self.scheme!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(
                f"expected integrator in {sorted(INTEGRATORS)}, got {self.integrator!r}"
            )
        if not 0 < self.cfl <= 1:
            raise ValueError(f"expected 0 < cfl <= 1, got {self.cfl}")


#: accuracy presets, fastest first
PRESETS = {
    "low": SolverSettings("upwind1", "euler", 0.9),
    "medium": SolverSettings("weno5", "rk2", 0.75),
    "high": SolverSettings("weno5", "rk3", 0.75),
}


def backward_reachable_tube(
    grid: Grid,
    dynamics: ControlAffineDynamics,
    target: np.ndarray,
    horizon: float,
    settings: SolverSettings | str = "high",
    times: np.ndarray | None = None,
    progress: Callable[[float, float], None] | None = None,
    fuse: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Value function of the backward reachable tube of ``target`` ({l < 0}) over ``[0, horizon]``.

    Args:
        target: ``l`` sampled on the grid, ``grid.shape``.
        times: time-to-go values at which to return V (default: just ``horizon``), ascending.
        progress: called as ``progress(tau, horizon)`` after every step.
        fuse: use the fused compiled right-hand side where one exists for the scheme and the
            grid's dimension (``schemes.FUSED``); ``False`` forces the per-axis path (its oracle).

    Returns:
        ``(times, values)`` with values shaped ``[len(times), *grid.shape]``.
    """
    if isinstance(settings, str):
        if settings not in PRESETS:
            raise ValueError(f"expected a preset in {sorted(PRESETS)}, got {settings!r}")
        settings = PRESETS[settings]
    if target.shape != grid.shape:
        raise ValueError(f"expected target shaped {grid.shape}, got {target.shape}")
    if not (horizon > 0 and np.isfinite(horizon)):
        raise ValueError(f"expected a finite horizon > 0, got {horizon}")
    if not (np.isfinite(grid.lo).all() and np.isfinite(grid.spacing).all()):
        raise ValueError(f"expected a grid of finite bounds and spacing, got {grid.lo}, {grid.hi}")
    if not np.isfinite(target).all():
        raise ValueError("expected a finite target function (check the radius and the grid)")
    times = np.array([horizon]) if times is None else np.asarray(times, dtype=float)
    x = grid.states
    alpha = dynamics.partial_max(x)
    rate = float((alpha / grid.spacing).sum(-1).max())
    if not np.isfinite(rate):
        raise ValueError(
            f"expected finite dynamics on the grid (the CFL rate is {rate}); check the speeds, "
            "bounds and the grid's size"
        )
    dt_max = settings.cfl / max(rate, 1e-12)
    if horizon / dt_max > 1e8:  # a solve that would never end in practice
        raise ValueError(
            f"expected at most 1e8 solver steps, the horizon {horizon} s needs {horizon / dt_max:.3g}"
        )
    step = INTEGRATORS[settings.integrator]
    terms = dynamics.on_grid_terms(x)
    alpha_flat = np.ascontiguousarray(alpha.reshape(-1, grid.ndim))

    fused = FUSED.get((settings.scheme, grid.ndim)) if fuse else None
    if fused is not None:
        rhs = fused(grid, terms, alpha_flat)
    else:

        def rhs(v):
            left, right = one_sided(grid, v, settings.scheme)
            return lax_friedrichs_compiled(terms, left, right, alpha_flat)

    v = target.astype(float).copy()
    out = np.empty((len(times), *grid.shape))
    tau, k = 0.0, 0
    while k < len(times) and times[k] <= 0.0:
        out[k] = v
        k += 1
    while k < len(times):
        dt = min(dt_max, times[k] - tau)
        v = np.minimum(step(rhs, v, dt), v, out=np.empty_like(v))
        tau += dt
        if progress is not None:
            progress(tau, float(times[-1]))
        if tau >= times[k] - 1e-12:
            out[k] = v
            k += 1
    return times, out
