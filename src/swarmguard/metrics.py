"""Safety and formation measures of a swarm state, and their summary over a run.

All distances in m, angles in rad. Pairs are counted once. These run at the metric interval, not in
the hot step, so they use SciPy's ``cKDTree`` directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .arrays import Ids, Positions
from .state import swarm_centroids

__all__ = [
    "Sample",
    "StableScale",
    "close_pairs",
    "sample",
    "stable_scale",
    "stranded",
    "swarm_scale",
    "wilson_interval",
]


@dataclass(frozen=True, eq=False)
class Sample:
    """Metrics of one state.

    Attributes:
        min_within: ``[S]`` smallest distance between two members of each swarm (inf if < 2 members).
        min_across: smallest distance between members of different swarms (inf if one swarm).
        collisions: number of UAV pairs (any swarms) closer than their collision radius.
        scale: ``[S]`` largest distance from a member to its swarm's centroid (the swarm scale).
    """

    min_within: np.ndarray
    min_across: float
    collisions: int
    scale: np.ndarray


def swarm_scale(pos: Positions, swarm: Ids, n_swarms: int) -> np.ndarray:
    """Largest member-to-centroid distance ``[S]`` of each swarm (seed Fig. 5b), 0 for an empty one."""
    d = np.linalg.norm(pos - swarm_centroids(pos, swarm, n_swarms)[swarm], axis=1)
    out = np.zeros(n_swarms)
    np.maximum.at(out, swarm, d)
    return out


def sample(
    pos: np.ndarray, swarm: np.ndarray, n_swarms: int, collision_radius: np.ndarray
) -> Sample:
    """Metrics of one state: separations, collision count, swarm scale.

    Args:
        pos: ``[N, 3]`` positions [m]; swarm: ``[N]`` ids in ``[0, n_swarms)``.
        collision_radius: ``[N]``; a pair (i, j) collides when closer than ``max(R_i, R_j)``.
    """
    n = pos.shape[0]
    min_within = np.full(n_swarms, np.inf)
    min_across = np.inf
    tree = cKDTree(pos)
    for s in range(n_swarms):
        members = np.flatnonzero(swarm == s)
        if members.size >= 2:
            d, _ = cKDTree(pos[members]).query(pos[members], k=2)
            min_within[s] = float(d[:, 1].min())
        others = np.flatnonzero(swarm != s)
        if members.size and others.size and s < n_swarms - 1:
            d, _ = cKDTree(pos[others]).query(pos[members], k=1)
            min_across = min(min_across, float(d.min()))
    rmax = float(collision_radius.max()) if n else 0.0
    collisions = 0
    if n >= 2 and rmax > 0:
        pairs = tree.query_pairs(rmax, output_type="ndarray")
        if pairs.size:
            d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
            r = np.maximum(collision_radius[pairs[:, 0]], collision_radius[pairs[:, 1]])
            collisions = int((d < r).sum())
    return Sample(min_within, min_across, collisions, swarm_scale(pos, swarm, n_swarms))


# --------------------------------------------------------------------------------------------------
# per-encounter measures (experiments/encounters.py): from sensed pictures and the final state


def close_pairs(pictures, collision_radius: np.ndarray, counted: np.ndarray) -> np.ndarray:
    """Codes ``i * N + j`` (i < j) of the pairs closer than their collision radius (the larger of
    the two) in k-nearest pictures (``neighbors.Neighbors``: ``idx``/``dist`` ``[N, k]``, -1 and
    inf where empty), unique, keeping the pairs with at least one ``counted`` UAV (``[N]`` bool;
    e.g. swarm members, so that two intruders meeting are not a collision of the swarms)."""
    n = collision_radius.shape[0]
    codes = []
    for pic in pictures:
        j = pic.idx
        ok = j >= 0
        i = np.broadcast_to(np.arange(n)[:, None], j.shape)
        jj = np.where(ok, j, 0)
        hit = ok & (pic.dist < np.maximum(collision_radius[:, None], collision_radius[jj]))
        hit &= counted[:, None] | counted[jj]
        a, b = i[hit], jj[hit]
        codes.append(np.minimum(a, b) * n + np.maximum(a, b))
    return np.unique(np.concatenate(codes)) if codes else np.zeros(0, np.int64)


def centroid_distances(pos: Positions, swarm: Ids, n_swarms: int) -> np.ndarray:
    """``[N]`` distance [m] of each member from its swarm's centroid."""
    return np.linalg.norm(pos - swarm_centroids(pos, swarm, n_swarms)[swarm], axis=1)


def stranded(pos: Positions, swarm: Ids, n_swarms: int, distance: float) -> np.ndarray:
    """``[S]`` members of each swarm farther than ``distance`` [m] from their swarm's centroid."""
    d = centroid_distances(pos, swarm, n_swarms)
    return np.bincount(swarm[d > distance], minlength=n_swarms)


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval ``(lo, hi)`` of a rate of ``k`` events in ``n`` trials (default: 95 %);
    ``(nan, nan)`` for ``n = 0``. Unlike the normal approximation it stays inside [0, 1], and for
    ``k = 0`` its upper bound is ``z² / (n + z²)`` (about 3.7 / n), not 0."""
    if n <= 0:
        return float("nan"), float("nan")
    p = k / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    lo = 0.0 if k <= 0 else max(0.0, centre - half)
    hi = 1.0 if k >= n else min(1.0, centre + half)
    return float(lo), float(hi)


# --------------------------------------------------------------------------------------------------
# the stable scale of a swarm (seed §5.2, simulation 2): how large it is once it has settled


@dataclass(frozen=True, eq=False)
class StableScale:
    """The stable scale of one swarm over a flight's steady window (:func:`stable_scale`).

    Attributes:
        scale: mean over the window of the mean member-to-centroid distance [m].
        settled: the scale stayed within ``tolerance * scale`` of its window mean over the whole
            window.
        settle_time: the first frame time [s] from which the scale stays inside that band to the
            end (NaN when it leaves the band in the last frame, i.e. never settles).
        spread: (max - min) / mean of the scale over the window (how steady it was).
        weave: mean |heading rate| of the members over the window [rad/s] (the heading weave of
            docs/model.md, "Known behaviour": it bounds how steady "stable" can be).
        series: ``[F]`` the mean member-to-centroid distance at each frame [m].
    """

    scale: float
    settled: bool
    settle_time: float
    spread: float
    weave: float
    series: np.ndarray

    def row(self) -> dict:
        """The scalars, as a study's case reports them."""
        return {
            "stable_scale_m": self.scale,
            "settled": self.settled,
            "settle_time_s": self.settle_time,
            "scale_spread": self.spread,
            "weave_rad_s": self.weave,
        }


def stable_scale(
    t: np.ndarray, pos: np.ndarray, psi: np.ndarray, window: float, tolerance: float = 0.1
) -> StableScale:
    """The stable scale of one swarm from its recorded frames.

    The scale at a frame is the mean distance of the members from their centroid (the mean, not
    the largest as in :func:`swarm_scale`: one straggler moves it less). Its stable value is its
    mean over the steady window, the last ``window`` seconds. The swarm has *settled* when the
    scale stays within ``tolerance`` (relative) of that mean over the whole window; a run that
    does not settle is flagged, and a study averages only settled runs.

    Args:
        t: ``[F]`` frame times [s], increasing; pos: ``[F, M, 3]`` member positions [m];
        psi: ``[F, M]`` member headings [rad]; window [s] > 0, at most the flight's length;
        tolerance: > 0, the band's half-width relative to the stable scale.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or pos.shape[:1] != t.shape or psi.shape != pos.shape[:2]:
        raise ValueError(f"expected t [F >= 2], pos [F, M, 3], psi [F, M]; got {t.shape}, "
                         f"{pos.shape}, {psi.shape}")  # fmt: skip
    if not (window > 0 and tolerance > 0):
        raise ValueError(f"expected window > 0 and tolerance > 0, got {window}, {tolerance}")
    r = np.linalg.norm(pos - pos.mean(axis=1, keepdims=True), axis=2).mean(axis=1)
    steady = t >= t[-1] - window - 1e-9
    if steady.sum() < 2:  # a window shorter than a frame: the last two frames
        steady[-2:] = True
    level = float(r[steady].mean())
    inside = np.abs(r - level) <= tolerance * max(level, 1e-12)
    # the first frame from which the scale stays inside the band to the end
    outside = np.flatnonzero(~inside)
    first = 0 if outside.size == 0 else int(outside[-1]) + 1
    settle_time = float(t[first]) if first < t.size else float("nan")
    settled = bool(inside[steady].all())
    spread = float((r[steady].max() - r[steady].min()) / max(level, 1e-12))
    dt = np.diff(t)
    rate = np.abs((psi[1:] - psi[:-1] + np.pi) % (2 * np.pi) - np.pi) / dt[:, None]
    weave = float(rate[steady[1:] & steady[:-1]].mean())
    return StableScale(level, settled, settle_time, spread, weave, r)
