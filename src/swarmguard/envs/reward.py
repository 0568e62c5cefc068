"""The learning UAVs' reward: progress along the route, spacing, and safety, with weights.

Per agent and per step::

    r = w_progress * progress + w_spacing * spacing
        - w_collision * collided - w_out_of_area * left_area - w_shield * shield_override

- ``progress`` in [-1, 1]: the step's displacement along the UAV's current route leg (from the
  previous waypoint, or the swarm's start, to the current one), divided by the distance flown
  ``V dt``: 1 flying down the leg, -1 flying back; 0 for a UAV without a route or past its end.
- ``spacing`` in [-1, 0]: ``-max(0, 1 - d / d_min)``, d the distance to the nearest sensed mate
  after the step and ``d_min`` the UAV's minimum interval (the dispersion rule's distance, seed
  §2.3): 0 at or beyond the interval, -1 at contact.
- ``collided``: 1 if another UAV lies within the pair's collision radius after the step (the
  agent terminates); ``left_area``: 1 if the UAV left the area (it terminates).
- ``shield_override``: 1 if the safety shield changed the agent's commanded heading rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._jit import jit

__all__ = [
    "RewardWeights",
    "progress_along_route",
    "progress_along_route_reference",
    "spacing_term",
]


@dataclass(frozen=True)
class RewardWeights:
    """The weights of the reward's terms (see the module docstring); all must be finite and >= 0."""

    progress: float = 1.0
    spacing: float = 0.5
    collision: float = 10.0
    out_of_area: float = 10.0
    shield: float = 0.1

    def __post_init__(self):
        for name in ("progress", "spacing", "collision", "out_of_area", "shield"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and np.isfinite(v) and v >= 0):
                raise ValueError(f"reward weight {name}: expected a finite number >= 0, got {v!r}")

    def total(self, progress, spacing, collided, left, overridden) -> np.ndarray:
        """The weighted reward ``[B]`` from the terms ``[B]``."""
        return (
            self.progress * progress
            + self.spacing * spacing
            - self.collision * collided
            - self.out_of_area * left
            - self.shield * overridden
        )


def progress_along_route_reference(pos0, pos1, waypoint, params, rows) -> np.ndarray:
    """NumPy oracle of :func:`progress_along_route`: ``[B]`` the displacement ``pos1 - pos0``
    of the UAVs ``rows`` along their current route leg, over its length."""
    w = waypoint[rows]
    first, last = params.waypoint_first[rows], params.waypoint_last[rows]
    live = (w >= 0) & (w <= last) & (params.waypoints.shape[0] > 0)
    if not live.any():
        return np.zeros(rows.shape[0])
    wps = params.waypoints
    wi = np.where(live, w, 0)
    b = wps[wi]
    a = np.where((wi > first)[:, None], wps[np.maximum(wi - 1, 0)], params.route_origin[rows])
    leg = b - a
    length = np.linalg.norm(leg, axis=1)
    u = leg / np.where(length > 0, length, 1.0)[:, None]
    d = pos1[rows] - pos0[rows]
    flown = np.linalg.norm(d, axis=1)
    along = np.einsum("ij,ij->i", d, u) / np.where(flown > 0, flown, 1.0)
    return np.where(live & (length > 0), along, 0.0)


def spacing_term(nearest_mate: np.ndarray, min_interval: np.ndarray) -> np.ndarray:
    """``[B]`` ``-max(0, 1 - d / d_min)`` (``inf`` distance: no mate sensed, 0)."""
    return -np.clip(1.0 - nearest_mate / min_interval, 0.0, 1.0)


@jit
def _progress_kernel(pos0, pos1, waypoint, first, last, waypoints, origin, rows, out):
    n_wp = waypoints.shape[0]
    for b in range(rows.shape[0]):
        i = rows[b]
        w = waypoint[i]
        out[b] = 0.0
        if w < 0 or w > last[i] or n_wp == 0:
            continue
        ux, uy, uz = waypoints[w, 0], waypoints[w, 1], waypoints[w, 2]
        if w > first[i]:
            ux, uy, uz = (
                ux - waypoints[w - 1, 0],
                uy - waypoints[w - 1, 1],
                uz - waypoints[w - 1, 2],
            )
        else:
            ux, uy, uz = ux - origin[i, 0], uy - origin[i, 1], uz - origin[i, 2]
        length = math.sqrt(ux * ux + uy * uy + uz * uz)
        dx, dy, dz = pos1[i, 0] - pos0[i, 0], pos1[i, 1] - pos0[i, 1], pos1[i, 2] - pos0[i, 2]
        flown = math.sqrt(dx * dx + dy * dy + dz * dz)
        if length > 0.0 and flown > 0.0:
            out[b] = (dx * ux + dy * uy + dz * uz) / (length * flown)


def progress_along_route(pos0, pos1, waypoint, params, rows) -> np.ndarray:
    """``[B]`` the displacement ``pos1 - pos0`` ``[N, 3]`` of the UAVs ``rows`` along their
    current route leg (``waypoint`` ``[N]``, legs from ``params``), over its length: in [-1, 1],
    0 without a live leg (compiled; :func:`progress_along_route_reference` is its oracle)."""
    out = np.empty(rows.shape[0])
    _progress_kernel(
        pos0, pos1, waypoint, params.waypoint_first, params.waypoint_last,
        np.ascontiguousarray(params.waypoints.reshape(-1, 3)), params.route_origin,
        np.ascontiguousarray(rows, np.int64), out,
    )  # fmt: skip
    return out
