"""What a UAV must evade: the threat picture the evasion rule reads (seed §3, §3.1).

Threats are UAVs of other swarms and non-cooperative intruders, sensed within the detection distance
(``neighbors.knn(..., mode=OTHER)``). For the evasion rule each UAV needs one point to turn away
from and one distance that sets the evasion weight:

- **own picture** (no mechanism, member mechanism): the threats within the UAV's evasion distance,
  averaged with weights 1/d^2 so the nearest dominates (the seed averages them with equal weights;
  with several threats around a UAV, equal weights can put the centroid in the gap between two of
  them). The distance is the nearest threat's.
- **common picture** (overall mechanism, §3.1): the same weighted average taken over every
  (member, threat) pair of the swarm within the evasion distance, and the smallest of those
  distances. Every member turns from one point by one weight, so the swarm turns as one body.

The point is NaN and the distance inf where no threat is within the evasion distance.
"""

from __future__ import annotations

import numpy as np

from ._jit import jit
from .neighbors import Neighbors

__all__ = ["threat_picture", "threat_picture_reference"]


@jit
def _picture_kernel(pos, swarm, idx, dist, evasion, common, n_swarms, out_point, out_dist):
    n, k = idx.shape
    acc = np.zeros((n_swarms, 4))
    near = np.full(n_swarms, np.inf)
    for i in range(n):
        sw = sx = sy = sz = 0.0
        for q in range(k):
            j = idx[i, q]
            if j < 0 or dist[i, q] >= evasion[i]:
                break  # rows are sorted by distance
            w = 1.0 / max(dist[i, q] * dist[i, q], 1e-12)
            sw += w
            sx += w * pos[j, 0]
            sy += w * pos[j, 1]
            sz += w * pos[j, 2]
        d0 = dist[i, 0] if idx[i, 0] >= 0 and dist[i, 0] < evasion[i] else np.inf
        if sw > 0.0:
            out_point[i, 0], out_point[i, 1], out_point[i, 2] = sx / sw, sy / sw, sz / sw
        else:
            out_point[i, 0] = out_point[i, 1] = out_point[i, 2] = np.nan
        out_dist[i] = d0
        if common[i]:
            s = swarm[i]
            acc[s, 0] += sw
            acc[s, 1] += sx
            acc[s, 2] += sy
            acc[s, 3] += sz
            near[s] = min(near[s], d0)
    for i in range(n):
        if common[i]:
            s = swarm[i]
            if acc[s, 0] > 0.0:
                for a in range(3):
                    out_point[i, a] = acc[s, a + 1] / acc[s, 0]
            else:
                out_point[i, 0] = out_point[i, 1] = out_point[i, 2] = np.nan
            out_dist[i] = near[s]


def threat_picture(
    pos: np.ndarray,
    swarm: np.ndarray,
    threats: Neighbors,
    evasion: np.ndarray,
    common: np.ndarray,
    n_swarms: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Point to evade ``[N, 3]`` [m] and distance for the evasion weight ``[N]`` [m] (compiled).

    Args:
        threats: threat neighbours of every UAV (other swarms, within the detection distance).
        evasion: ``[N]`` evasion distance [m]; common: ``[N]`` bool, use the swarm's common picture.
    """
    n = pos.shape[0]
    point, dist = np.empty((n, 3)), np.empty(n)
    _picture_kernel(
        pos, swarm, threats.idx, threats.dist, evasion, common, int(n_swarms), point, dist
    )
    return point, dist


def threat_picture_reference(pos, swarm, threats, evasion, common, n_swarms):
    """NumPy oracle of :func:`threat_picture`."""
    valid = (threats.idx >= 0) & (threats.dist < evasion[:, None])
    w = np.where(valid, 1.0 / np.maximum(threats.dist, 1e-6) ** 2, 0.0)
    p = pos[np.maximum(threats.idx, 0)]
    sw = w.sum(axis=1)
    sp = (w[..., None] * p).sum(axis=1)
    d0 = np.where(valid[:, 0], threats.dist[:, 0], np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        point = np.where((sw > 0)[:, None], sp / sw[:, None], np.nan)
    if common.any():
        cs = np.bincount(swarm, weights=np.where(common, sw, 0.0), minlength=n_swarms)
        cp = np.stack(
            [
                np.bincount(swarm, weights=np.where(common, sp[:, a], 0.0), minlength=n_swarms)
                for a in range(3)
            ],
            axis=1,
        )
        near = np.full(n_swarms, np.inf)
        np.minimum.at(near, swarm[common], d0[common])
        with np.errstate(invalid="ignore", divide="ignore"):
            cpoint = np.where((cs > 0)[:, None], cp / cs[:, None], np.nan)
        point = np.where(common[:, None], cpoint[swarm], point)
        d0 = np.where(common, near[swarm], d0)
    return point, d0
