"""Cartesian grids for level-set functions, with periodic dimensions (angles)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Grid"]


@dataclass(frozen=True, eq=False)
class Grid:
    """A regular grid over a box.

    Attributes:
        lo, hi: ``[D]`` corners of the box. Along a periodic dimension ``hi`` is identified with
            ``lo`` and not stored (``shape`` points at ``lo + i * (hi - lo) / shape``).
        shape: points per dimension.
        periodic: ``[D]`` bool.
    """

    lo: np.ndarray
    hi: np.ndarray
    shape: tuple[int, ...]
    periodic: tuple[bool, ...]

    @classmethod
    def from_bounds(cls, lo, hi, shape, periodic=None) -> Grid:
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        shape = tuple(int(s) for s in shape)
        periodic = tuple(bool(p) for p in (periodic or (False,) * len(shape)))
        if not (lo.shape == hi.shape == (len(shape),) == (len(periodic),)):
            raise ValueError(
                f"expected lo, hi, shape, periodic of one length, got {lo}, {hi}, {shape}"
            )
        with np.errstate(over="ignore", invalid="ignore"):
            finite = np.isfinite(lo).all() and np.isfinite(hi).all() and np.isfinite(hi - lo).all()
        if not finite:
            raise ValueError(f"expected finite bounds with a finite extent, got {lo}, {hi}")
        if (hi <= lo).any() or min(shape) < 3:
            raise ValueError(f"expected hi > lo and >= 3 points per axis, got {lo}, {hi}, {shape}")
        return cls(lo, hi, shape, periodic)

    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def spacing(self) -> np.ndarray:
        """``[D]`` grid step per dimension."""
        n = np.array(self.shape, dtype=float)
        return (self.hi - self.lo) / np.where(self.periodic, n, n - 1)

    def axis(self, d: int) -> np.ndarray:
        """Coordinates along dimension ``d``."""
        return self.lo[d] + np.arange(self.shape[d]) * self.spacing[d]

    @property
    def states(self) -> np.ndarray:
        """Every grid point's coordinates, ``[*shape, D]``."""
        return np.stack(np.meshgrid(*(self.axis(d) for d in range(self.ndim)), indexing="ij"), -1)

    @property
    def cell_volume(self) -> float:
        return float(np.prod(self.spacing))
