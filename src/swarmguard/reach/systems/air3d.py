"""Air3D: the planar two-aircraft game (Mitchell, Bayen & Tomlin, IEEE TAC 2005), the example system
the decision layer uses (seed §4.1, relative dynamics of a pair), and its no-manoeuvre closed form.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..dynamics import ControlAffineDynamics
from ..grid import Grid

__all__ = ["Air3D", "Air3DBands", "straight_line_conflict"]


@dataclass(frozen=True)
class Air3D(ControlAffineDynamics):
    """The planar two-aircraft game in the evader's frame (Mitchell, Bayen & Tomlin 2005).

    State (x_r, y_r, ψ_r): the other UAV's position relative to the evader (m) and heading relative to
    the evader's (rad). Evader speed ``va``, turn rate u ∈ [−u_max, u_max]; pursuer speed ``vb``, turn
    rate d ∈ [−d_max, d_max]::

        x_r' = −va + vb cos ψ_r + u y_r
        y_r' =       vb sin ψ_r − u x_r
        ψ_r' = d − u
    """

    va: float = 5.0
    vb: float = 5.0
    u_bound: float = 1.0
    d_bound: float = 1.0

    @property
    def u_max(self) -> np.ndarray:  # type: ignore[override]
        return np.array([self.u_bound])

    @property
    def d_max(self) -> np.ndarray:  # type: ignore[override]
        return np.array([self.d_bound])

    def open_loop(self, x):
        return np.stack(
            [-self.va + self.vb * np.cos(x[..., 2]), self.vb * np.sin(x[..., 2]), 0.0 * x[..., 2]],
            -1,
        )

    def control_jacobian(self, x):
        return np.stack([x[..., 1], -x[..., 0], -np.ones_like(x[..., 0])], -1)[..., None]

    def disturbance_jacobian(self, x):
        z = np.zeros_like(x[..., 0])
        return np.stack([z, z, np.ones_like(z)], -1)[..., None]

    def no_manoeuvre(self) -> Air3D:
        """The evader holds its course (u_max = 0); the pursuer keeps its bound."""
        return replace(self, u_bound=0.0)


def straight_line_conflict(grid: Grid, dynamics: Air3D, radius: float, horizon: float):
    """Nominal conflict set, both UAVs straight: ``min_{t∈[0,T]} ‖p + w t‖ − R`` in closed form,
    ``w = (−va + vb cos ψ_r, vb sin ψ_r)``."""
    x = grid.states
    w = np.stack(
        [-dynamics.va + dynamics.vb * np.cos(x[..., 2]), dynamics.vb * np.sin(x[..., 2])], -1
    )
    p = x[..., :2]
    ww = (w * w).sum(-1)
    t = np.clip(-(p * w).sum(-1) / np.where(ww > 0, ww, 1.0), 0.0, horizon)
    return np.linalg.norm(p + w * t[..., None], axis=-1) - radius


@dataclass(frozen=True)
class Air3DBands(Air3D):
    """Air3D with both speeds known only to a band: ``va ± va_band``, ``vb ± vb_band`` [m/s].

    The speed errors are two more disturbance inputs (the other player picks them, within their
    bounds, at every instant)::

        x_r' = −(va + δa) + (vb + δb) cos ψ_r + u y_r,   y_r' = (vb + δb) sin ψ_r − u x_r

    so a table solved for the bands' mid speeds is conservative for every constant pair of speeds
    inside them: those are among the disturbance's choices.
    """

    va_band: float = 0.0
    vb_band: float = 0.0

    @property
    def d_max(self) -> np.ndarray:  # type: ignore[override]
        return np.array([self.d_bound, self.va_band, self.vb_band])

    def disturbance_jacobian(self, x):
        z, one = np.zeros_like(x[..., 0]), np.ones_like(x[..., 0])
        c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
        return np.stack(
            [np.stack([z, -one, c], -1), np.stack([z, z, s], -1), np.stack([one, z, z], -1)], -2
        )
