"""Vectorised multilinear interpolation of grid values and their gradients (periodic-aware)."""

from __future__ import annotations

import numpy as np

from .grid import Grid

__all__ = ["gradient", "interpolate"]


def gradient(grid: Grid, values: np.ndarray) -> np.ndarray:
    """Central-difference gradient ``[*shape, D]`` (one-sided at non-periodic ends, wrapped on
    periodic ones)."""
    out = []
    for a in range(grid.ndim):
        h = float(grid.spacing[a])
        if grid.periodic[a]:
            out.append((np.roll(values, -1, a) - np.roll(values, 1, a)) / (2 * h))
        else:
            out.append(np.gradient(values, h, axis=a))
    return np.stack(out, -1)


def interpolate(grid: Grid, values: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Multilinear interpolation of ``values`` (``[*shape]`` or ``[*shape, C]``) at ``points``
    ``[M, D]``; points outside a non-periodic range are clamped to it. Returns ``[M]`` or ``[M, C]``."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    d = grid.ndim
    if pts.shape[1] != d:
        raise ValueError(f"expected points shaped [M, {d}], got {pts.shape}")
    lo_idx, frac = [], []
    for a in range(d):
        n = grid.shape[a]
        s = (pts[:, a] - grid.lo[a]) / grid.spacing[a]
        if grid.periodic[a]:
            s = np.mod(s, n)
            i0 = np.floor(s).astype(np.int64)
            lo_idx.append((i0 % n, (i0 + 1) % n))
        else:
            s = np.clip(s, 0.0, n - 1)
            i0 = np.minimum(np.floor(s).astype(np.int64), n - 2)
            lo_idx.append((i0, i0 + 1))
        frac.append(s - np.floor(s) if grid.periodic[a] else s - i0)
    out = 0.0
    for corner in range(2**d):
        w = np.ones(pts.shape[0])
        idx = []
        for a in range(d):
            bit = (corner >> a) & 1
            idx.append(lo_idx[a][bit])
            w = w * (frac[a] if bit else 1.0 - frac[a])
        v = values[tuple(idx)]
        out = out + (w[:, None] * v if v.ndim > 1 else w * v)
    return out
