"""Routes: each UAV's current homing target, and swarm-level waypoint capture.

A swarm follows its route of waypoints (seed's "tracking signal", eqs 18–19). The swarm, not each
member, captures a waypoint: when the swarm's centroid is inside the capture radius, every member moves
on to the next one. Past the last waypoint the route is done and the target is NaN (homing goes
quiet). Waypoint indices point into ``FlightParams.waypoints``; ``waypoint_last`` is the last index of
each UAV's route (-1 for no route).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit

__all__ = ["capture", "capture_reference", "targets", "targets_reference"]


@jit
def _targets_kernel(waypoint, waypoints, last, out):
    for i in range(waypoint.shape[0]):
        w = waypoint[i]
        if 0 <= w <= last[i]:
            out[i, 0], out[i, 1], out[i, 2] = waypoints[w, 0], waypoints[w, 1], waypoints[w, 2]
        else:
            out[i, 0] = out[i, 1] = out[i, 2] = np.nan


def targets(waypoint: np.ndarray, waypoints: np.ndarray, last: np.ndarray) -> np.ndarray:
    """Current target ``[N, 3]`` [m] of every UAV; NaN rows where there is none (compiled)."""
    out = np.empty((waypoint.shape[0], 3))
    _targets_kernel(waypoint, waypoints.reshape(-1, 3), last, out)
    return out


def targets_reference(waypoint, waypoints, last) -> np.ndarray:
    """NumPy oracle of :func:`targets`."""
    live = (waypoint >= 0) & (waypoint <= last)
    if waypoints.shape[0] == 0:
        return np.full((waypoint.shape[0], 3), np.nan)
    return np.where(live[:, None], waypoints[np.where(live, waypoint, 0)], np.nan)


@jit
def _capture_kernel(pos, swarm, waypoint, target, radius, last, n_swarms, out):
    cen = np.zeros((n_swarms, 3))
    cnt = np.zeros(n_swarms)
    for i in range(pos.shape[0]):
        s = swarm[i]
        cen[s, 0] += pos[i, 0]
        cen[s, 1] += pos[i, 1]
        cen[s, 2] += pos[i, 2]
        cnt[s] += 1.0
    for i in range(pos.shape[0]):
        s = swarm[i]
        out[i] = waypoint[i]
        if waypoint[i] < 0 or waypoint[i] > last[i]:
            continue
        dx = cen[s, 0] / cnt[s] - target[i, 0]
        dy = cen[s, 1] / cnt[s] - target[i, 1]
        dz = cen[s, 2] / cnt[s] - target[i, 2]
        if math.sqrt(dx * dx + dy * dy + dz * dz) < radius[i]:
            out[i] = waypoint[i] + 1


def capture(pos, swarm, waypoint, target, radius, last, n_swarms: int) -> np.ndarray:
    """Waypoint indices ``[N]`` after capture (compiled).

    Args:
        pos: ``[N, 3]`` positions after the move [m]; swarm: ``[N]`` ids.
        waypoint: ``[N]`` current indices; target: ``[N, 3]`` their positions (from :func:`targets`).
        radius: ``[N]`` capture radius [m]; last: ``[N]`` last index of each route.
    """
    out = np.empty_like(waypoint)
    _capture_kernel(pos, swarm, waypoint, target, radius, last, int(n_swarms), out)
    return out


def capture_reference(pos, swarm, waypoint, target, radius, last, n_swarms: int) -> np.ndarray:
    """NumPy oracle of :func:`capture`."""
    counts = np.maximum(np.bincount(swarm, minlength=n_swarms), 1)
    centroid = (
        np.stack([np.bincount(swarm, weights=pos[:, a], minlength=n_swarms) for a in range(3)], 1)
        / counts[:, None]
    )
    live = (waypoint >= 0) & (waypoint <= last)
    gap = np.linalg.norm(centroid[swarm] - np.where(live[:, None], target, 0.0), axis=1)
    return np.where(live & (gap < radius), waypoint + 1, waypoint)
