"""Spatial derivatives, numerical Hamiltonian and time integrators for level-set PDEs.

Each scheme is a function chosen by name in :class:`~.solver.SolverSettings`; the solver calls it
without knowing which it is. References: Osher & Fedkiw, *Level Set Methods* (2003), §3.3 (ENO/WENO),
§5.3 (Lax–Friedrichs); Shu & Osher (1988) for TVD Runge–Kutta.
"""

from __future__ import annotations

from collections.abc import Callable

import numba
import numpy as np

from .grid import Grid

__all__ = [
    "DERIVATIVES",
    "INTEGRATORS",
    "lax_friedrichs",
    "lax_friedrichs_compiled",
    "one_sided",
    "upwind1",
    "weno5",
    "weno5_reference",
]

_GHOST = 3


def _pad(v: np.ndarray, axis: int, periodic: bool) -> np.ndarray:
    """Three ghost cells each side: wrapped if periodic, else linearly extrapolated."""
    if periodic:
        return np.concatenate(
            [np.take(v, range(-_GHOST, 0), axis), v, np.take(v, range(_GHOST), axis)], axis
        )
    lo0, lo1 = np.take(v, [0], axis), np.take(v, [1], axis)
    hi0, hi1 = np.take(v, [-1], axis), np.take(v, [-2], axis)
    left = [lo0 + (k + 1) * (lo0 - lo1) for k in reversed(range(_GHOST))]
    right = [hi0 + (k + 1) * (hi0 - hi1) for k in range(_GHOST)]
    return np.concatenate([*left, v, *right], axis)


def _diffs(v: np.ndarray, axis: int, h: float, periodic: bool) -> tuple[np.ndarray, int]:
    """Backward differences D⁻ on the padded array: ``d[j] = (P[j+1] - P[j]) / h``."""
    p = _pad(v, axis, periodic)
    return np.diff(p, axis=axis) / h, v.shape[axis]


def _window(d: np.ndarray, axis: int, start: int, n: int) -> np.ndarray:
    idx = [slice(None)] * d.ndim
    idx[axis] = slice(start, start + n)
    return d[tuple(idx)]


def upwind1(v: np.ndarray, axis: int, h: float, periodic: bool) -> tuple[np.ndarray, np.ndarray]:
    """First-order one-sided derivatives (left, right)."""
    d, n = _diffs(v, axis, h, periodic)
    # d[j] is the difference between padded points j and j+1; point i sits at padded index i+3
    return _window(d, axis, _GHOST - 1, n), _window(d, axis, _GHOST, n)


def _weno(v1, v2, v3, v4, v5):
    p1 = v1 / 3 - 7 * v2 / 6 + 11 * v3 / 6
    p2 = -v2 / 6 + 5 * v3 / 6 + v4 / 3
    p3 = v3 / 3 + 5 * v4 / 6 - v5 / 6
    s1 = 13 / 12 * (v1 - 2 * v2 + v3) ** 2 + 0.25 * (v1 - 4 * v2 + 3 * v3) ** 2
    s2 = 13 / 12 * (v2 - 2 * v3 + v4) ** 2 + 0.25 * (v2 - v4) ** 2
    s3 = 13 / 12 * (v3 - 2 * v4 + v5) ** 2 + 0.25 * (3 * v3 - 4 * v4 + v5) ** 2
    eps = 1e-6 * np.maximum.reduce([v1 * v1, v2 * v2, v3 * v3, v4 * v4, v5 * v5]) + 1e-30
    a1, a2, a3 = 0.1 / (s1 + eps) ** 2, 0.6 / (s2 + eps) ** 2, 0.3 / (s3 + eps) ** 2
    return (a1 * p1 + a2 * p2 + a3 * p3) / (a1 + a2 + a3)


def weno5_reference(v, axis: int, h: float, periodic: bool) -> tuple[np.ndarray, np.ndarray]:
    """NumPy oracle of :func:`weno5`."""
    d, n = _diffs(v, axis, h, periodic)
    # D⁻ at point i is d[i + 2]; the left stencil uses D⁻ at i-2..i+2, the right one D⁺ = D⁻ at i+1
    w = [_window(d, axis, s, n) for s in range(6)]  # w[s][i] = D⁻ at point i + s - 2
    left = _weno(w[0], w[1], w[2], w[3], w[4])
    right = _weno(w[5], w[4], w[3], w[2], w[1])
    return left, right


@numba.njit(cache=True, nogil=True, inline="always")
def _weno1(v1, v2, v3, v4, v5):
    p1 = v1 / 3 - 7 * v2 / 6 + 11 * v3 / 6
    p2 = -v2 / 6 + 5 * v3 / 6 + v4 / 3
    p3 = v3 / 3 + 5 * v4 / 6 - v5 / 6
    s1 = 13 / 12 * (v1 - 2 * v2 + v3) ** 2 + 0.25 * (v1 - 4 * v2 + 3 * v3) ** 2
    s2 = 13 / 12 * (v2 - 2 * v3 + v4) ** 2 + 0.25 * (v2 - v4) ** 2
    s3 = 13 / 12 * (v3 - 2 * v4 + v5) ** 2 + 0.25 * (3 * v3 - 4 * v4 + v5) ** 2
    eps = 1e-6 * max(v1 * v1, v2 * v2, v3 * v3, v4 * v4, v5 * v5) + 1e-30
    a1, a2, a3 = 0.1 / (s1 + eps) ** 2, 0.6 / (s2 + eps) ** 2, 0.3 / (s3 + eps) ** 2
    return (a1 * p1 + a2 * p2 + a3 * p3) / (a1 + a2 + a3)


@numba.njit(cache=True, nogil=True, parallel=True)
def _weno_rows(rows, h, periodic, left, right):
    """WENO5 along the last axis of ``rows`` [M, n], ghost values as in :func:`_pad`."""
    m, n = rows.shape
    for r in numba.prange(m):
        p = np.empty(n + 2 * _GHOST)
        for i in range(n):
            p[i + _GHOST] = rows[r, i]
        for k in range(_GHOST):
            if periodic:
                p[_GHOST - 1 - k] = rows[r, n - 1 - k]
                p[n + _GHOST + k] = rows[r, k]
            else:
                p[_GHOST - 1 - k] = rows[r, 0] + (k + 1) * (rows[r, 0] - rows[r, 1])
                p[n + _GHOST + k] = rows[r, n - 1] + (k + 1) * (rows[r, n - 1] - rows[r, n - 2])
        d = np.empty(n + 2 * _GHOST - 1)
        for j in range(d.shape[0]):
            d[j] = (p[j + 1] - p[j]) / h
        for i in range(n):
            left[r, i] = _weno1(d[i], d[i + 1], d[i + 2], d[i + 3], d[i + 4])
            right[r, i] = _weno1(d[i + 5], d[i + 4], d[i + 3], d[i + 2], d[i + 1])


def weno5(v: np.ndarray, axis: int, h: float, periodic: bool) -> tuple[np.ndarray, np.ndarray]:
    """Fifth-order WENO one-sided derivatives (left, right), Osher & Fedkiw eqs (3.28)–(3.35).

    Compiled along rows: the axis is moved last, each row is padded with three ghost cells
    (wrapped, or linearly extrapolated) and differenced once.
    """
    rows = np.ascontiguousarray(np.moveaxis(v, axis, -1))
    shape = rows.shape
    flat = rows.reshape(-1, shape[-1])
    left, right = np.empty_like(flat), np.empty_like(flat)
    _weno_rows(flat, float(h), bool(periodic), left, right)
    return (
        np.moveaxis(left.reshape(shape), -1, axis),
        np.moveaxis(right.reshape(shape), -1, axis),
    )


#: spatial derivative schemes by name
DERIVATIVES: dict[str, Callable] = {"upwind1": upwind1, "weno5": weno5}


def one_sided(grid: Grid, v: np.ndarray, scheme: str) -> tuple[list, list]:
    """Left and right derivatives along every axis."""
    f = DERIVATIVES[scheme]
    pairs = [f(v, a, float(grid.spacing[a]), grid.periodic[a]) for a in range(grid.ndim)]
    return [p[0] for p in pairs], [p[1] for p in pairs]


def lax_friedrichs(hamiltonian, left, right, alpha) -> np.ndarray:
    """Lax–Friedrichs right-hand side of ``∂V/∂τ = H(x, ∇V)``: H(x, (p⁻+p⁺)/2) + Σ α_i (p⁺_i − p⁻_i)/2.

    This is Osher & Fedkiw's (5.3) written for the time-to-go form: with ``φ_t + Ĥ = 0`` and
    ``Ĥ = −H``, the dissipation enters with a plus sign. ``alpha`` ``[..., D]`` bounds |∂H/∂p_i|
    (from the dynamics), which makes the scheme monotone. ``hamiltonian(p)`` is evaluated on the
    grid's states (``ControlAffineDynamics.on_grid``).
    """
    pm = np.stack([(a + b) / 2 for a, b in zip(left, right, strict=True)], -1)
    dp = np.stack([(b - a) / 2 for a, b in zip(left, right, strict=True)], -1)
    return hamiltonian(pm) + (alpha * dp).sum(-1)


@numba.njit(cache=True, nogil=True, parallel=True)
def _lf_kernel(left, right, f, gu, gd, su, sd, alpha, out):
    """Lax–Friedrichs right-hand side on flattened points: ``left``/``right`` are ``[D, M]``."""
    d, m = left.shape
    for j in numba.prange(m):
        h = 0.0
        diss = 0.0
        for i in range(d):
            h += 0.5 * (left[i, j] + right[i, j]) * f[j, i]
            diss += alpha[j, i] * 0.5 * (right[i, j] - left[i, j])
        for k in range(gu.shape[2]):
            acc = 0.0
            for i in range(d):
                acc += 0.5 * (left[i, j] + right[i, j]) * gu[j, i, k]
            h += su[k] * abs(acc)
        for k in range(gd.shape[2]):
            acc = 0.0
            for i in range(d):
                acc += 0.5 * (left[i, j] + right[i, j]) * gd[j, i, k]
            h += sd[k] * abs(acc)
        out[j] = h + diss


def lax_friedrichs_compiled(terms, left, right, alpha_flat) -> np.ndarray:
    """Compiled :func:`lax_friedrichs` for control-affine dynamics (``on_grid_terms``)."""
    shape = left[0].shape
    lf = np.stack([a.reshape(-1) for a in left])
    rt = np.stack([a.reshape(-1) for a in right])
    out = np.empty(lf.shape[1])
    _lf_kernel(lf, rt, *terms, alpha_flat, out)
    return out.reshape(shape)


def euler(rhs, v, dt):
    return v + dt * rhs(v)


def rk2(rhs, v, dt):
    v1 = v + dt * rhs(v)
    return 0.5 * v + 0.5 * (v1 + dt * rhs(v1))


def rk3(rhs, v, dt):
    v1 = v + dt * rhs(v)
    v2 = 0.75 * v + 0.25 * (v1 + dt * rhs(v1))
    return v / 3 + 2 / 3 * (v2 + dt * rhs(v2))


#: TVD time integrators by name
INTEGRATORS: dict[str, Callable] = {"euler": euler, "rk2": rk2, "rk3": rk3}
