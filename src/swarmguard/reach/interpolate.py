"""Vectorised multilinear interpolation of grid values and their gradients (periodic-aware).

A table is defined on its box only. :func:`interpolate` says what happens to a point outside the
box of a non-periodic axis: ``outside="raise"`` (the default) refuses it with a ValueError that
counts the points and shows the first, ``"nan"`` returns NaN there, and ``"clamp"`` evaluates the
table at the nearest point of the box (the old quiet behaviour, now only on request). With
``return_outside=True`` the mask of those points comes back too, so a caller can count them.
"""

from __future__ import annotations

import numpy as np

from .grid import Grid

__all__ = ["OUTSIDE", "gradient", "interpolate", "outside_box"]

#: what :func:`interpolate` does with points outside the table's box
OUTSIDE = ("raise", "nan", "clamp")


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


def outside_box(grid: Grid, points: np.ndarray) -> np.ndarray:
    """``[M]`` bool: the point lies outside the box ``[lo, hi]`` along some non-periodic axis, or
    has a non-finite coordinate. Periodic axes wrap and are never outside."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    out = ~np.isfinite(pts).all(axis=1)
    for a in range(grid.ndim):
        if not grid.periodic[a]:
            out |= (pts[:, a] < grid.lo[a]) | (pts[:, a] > grid.hi[a])
    return out


def interpolate(
    grid: Grid,
    values: np.ndarray,
    points: np.ndarray,
    outside: str = "raise",
    return_outside: bool = False,
):
    """Multilinear interpolation of ``values`` (``[*shape]`` or ``[*shape, C]``) at ``points``
    ``[M, D]``. Returns ``[M]`` or ``[M, C]``.

    Args:
        outside: what to do with points outside the box of a non-periodic axis (or with a
            non-finite coordinate): ``"raise"`` a ValueError, give ``"nan"``, or ``"clamp"`` them
            to the box (a non-finite point still gives NaN).
        return_outside: also return the ``[M]`` bool mask of those points: ``(values, mask)``.
    """
    if outside not in OUTSIDE:
        raise ValueError(f"expected outside in {OUTSIDE}, got {outside!r}")
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    d = grid.ndim
    if pts.shape[1] != d:
        raise ValueError(f"expected points shaped [M, {d}], got {pts.shape}")
    off = outside_box(grid, pts)
    n_off = int(off.sum())
    if n_off and outside == "raise":
        first = pts[np.argmax(off)]
        raise ValueError(
            f"{n_off} of {pts.shape[0]} points lie outside the table's box "
            f"[{grid.lo.tolist()}, {grid.hi.tolist()}] (first: {first.tolist()}); pass "
            "outside='nan' or outside='clamp' to accept them"
        )
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        pts = np.where(bad[:, None], grid.lo, pts)  # any point of the box: replaced by NaN below
    lo_idx, frac = [], []
    for a in range(d):
        n = grid.shape[a]
        s = (pts[:, a] - grid.lo[a]) / grid.spacing[a]
        if grid.periodic[a]:
            s = np.mod(s, n)
            i0 = np.floor(s).astype(np.int64)
            lo_idx.append((i0 % n, (i0 + 1) % n))
        else:
            s = np.clip(s, 0.0, n - 1)  # inside the box this only absorbs rounding at hi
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
    nan_at = off if outside == "nan" else bad
    if nan_at.any():
        out = np.asarray(out, dtype=float).copy()
        out[nan_at] = np.nan
    return (out, off) if return_outside else out
