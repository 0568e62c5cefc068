"""Dynamics of a two-player game, declared once; the solver derives the rest.

A control-affine game ``x' = f(x) + G_u(x) u + G_d(x) d`` with box bounds on the control u (the
UAV, player 1) and the disturbance d (the other UAV, player 2). From that declaration,
:meth:`ControlAffineDynamics.hamiltonian` gives ``H(x, p) = max_u min_d p·f(x, u, d)`` (the UAV
avoids, the other pursues) and :meth:`optimal_control` gives the maximising control (the best evasive
control). The bounds of the dissipation that Lax–Friedrichs needs are derived from the same terms.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

__all__ = ["ControlAffineDynamics", "HeldControl"]


class ControlAffineDynamics(ABC):
    """Base: subclasses define ``open_loop``, ``control_jacobian``, ``disturbance_jacobian`` and the
    bounds ``u_max``, ``d_max`` (symmetric boxes). ``control_mode``: ``"max"`` (avoid, the default)
    or ``"min"``; the disturbance plays the other way."""

    u_max: np.ndarray
    d_max: np.ndarray
    control_mode: str = "max"

    @abstractmethod
    def open_loop(self, x: np.ndarray) -> np.ndarray:
        """f(x): ``[..., D] -> [..., D]``."""

    @abstractmethod
    def control_jacobian(self, x: np.ndarray) -> np.ndarray:
        """G_u(x): ``[..., D] -> [..., D, U]``."""

    @abstractmethod
    def disturbance_jacobian(self, x: np.ndarray) -> np.ndarray:
        """G_d(x): ``[..., D] -> [..., D, W]``."""

    def no_manoeuvre(self) -> ControlAffineDynamics:
        """The same system with the control held at zero (the UAV flies on): what the
        no-manoeuvre conflict set (seed §3.3, set (2)) is solved for. This default wraps the
        system with a zero control bound; a system may return a cheaper equivalent of its own."""
        return HeldControl(self)

    def _sign(self) -> float:
        return 1.0 if self.control_mode == "max" else -1.0

    def optimal_control(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The control that extremises p·G_u u over the box: bang-bang, ``[..., U]``."""
        gu = np.einsum("...d,...du->...u", p, self.control_jacobian(x))
        return self._sign() * np.sign(gu) * self.u_max

    def optimal_disturbance(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        gd = np.einsum("...d,...dw->...w", p, self.disturbance_jacobian(x))
        return -self._sign() * np.sign(gd) * self.d_max

    def hamiltonian(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``H(x, p) = p·f(x) + sign·(|p·G_u| u_max) − sign·(|p·G_d| d_max)``, shape ``[...]``."""
        s = self._sign()
        gu = np.einsum("...d,...du->...u", p, self.control_jacobian(x))
        gd = np.einsum("...d,...dw->...w", p, self.disturbance_jacobian(x))
        return (
            np.einsum("...d,...d->...", p, self.open_loop(x))
            + s * (np.abs(gu) * self.u_max).sum(-1)
            - s * (np.abs(gd) * self.d_max).sum(-1)
        )

    def on_grid_terms(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        """Flattened ``f [M, D]``, ``G_u [M, D, U]``, ``G_d [M, D, W]``, the signed bounds
        ``s*u_max [U]`` and ``-s*d_max [W]`` on fixed states: what a compiled solver step needs."""
        s = self._sign()
        m, d = int(np.prod(x.shape[:-1])), x.shape[-1]
        f = np.ascontiguousarray(self.open_loop(x).reshape(m, d))
        gu = np.ascontiguousarray(self.control_jacobian(x).reshape(m, d, -1))
        gd = np.ascontiguousarray(self.disturbance_jacobian(x).reshape(m, d, -1))
        return f, gu, gd, s * np.asarray(self.u_max, float), -s * np.asarray(self.d_max, float)

    def on_grid(self, x: np.ndarray):
        """``H(p)`` on fixed states ``x`` ``[..., D]``: f, G_u and G_d are evaluated once, so each
        call is a few multiply-adds per point (the solver calls it several times per step)."""
        s = self._sign()
        f, gu, gd = self.open_loop(x), self.control_jacobian(x), self.disturbance_jacobian(x)
        dims = range(x.shape[-1])

        def hamiltonian(p: np.ndarray) -> np.ndarray:
            out = sum(p[..., i] * f[..., i] for i in dims)
            for k in range(gu.shape[-1]):
                out = out + s * self.u_max[k] * np.abs(sum(p[..., i] * gu[..., i, k] for i in dims))
            for k in range(gd.shape[-1]):
                out = out - s * self.d_max[k] * np.abs(sum(p[..., i] * gd[..., i, k] for i in dims))
            return out

        return hamiltonian

    def partial_max(self, x: np.ndarray) -> np.ndarray:
        """``[..., D]`` bound on |∂H/∂p_i| = |f_i| + Σ|G_u| u_max + Σ|G_d| d_max (LF dissipation)."""
        return (
            np.abs(self.open_loop(x))
            + np.einsum("...du,u->...d", np.abs(self.control_jacobian(x)), self.u_max)
            + np.einsum("...dw,w->...d", np.abs(self.disturbance_jacobian(x)), self.d_max)
        )


class HeldControl(ControlAffineDynamics):
    """``inner`` with its control held at zero: the same drift and disturbance, ``u_max = 0``."""

    def __init__(self, inner: ControlAffineDynamics) -> None:
        self.inner = inner
        self.control_mode = inner.control_mode

    @property
    def u_max(self) -> np.ndarray:  # type: ignore[override]
        return np.zeros_like(np.asarray(self.inner.u_max, dtype=float))

    @property
    def d_max(self) -> np.ndarray:  # type: ignore[override]
        return np.asarray(self.inner.d_max, dtype=float)

    def open_loop(self, x: np.ndarray) -> np.ndarray:
        return self.inner.open_loop(x)

    def control_jacobian(self, x: np.ndarray) -> np.ndarray:
        return self.inner.control_jacobian(x)

    def disturbance_jacobian(self, x: np.ndarray) -> np.ndarray:
        return self.inner.disturbance_jacobian(x)
