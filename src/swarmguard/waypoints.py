"""Routes: each UAV's homing target, and swarm-level waypoint capture.

A swarm follows its route of waypoints (the seed's "tracking signal", eqs 18–19). The swarm, not
each member, captures a waypoint. When the swarm's centroid comes inside the capture radius, every
member moves on to the next waypoint. Past the last one the route is done and the target is NaN
(homing goes quiet), unless the swarm *holds* (``hold``, per UAV): then every member keeps homing
on the last waypoint itself, so the swarm loiters at its destination and its stragglers join it.

The homing target comes in two kinds (``lookahead``, per swarm):

- ``lookahead = 0``: the waypoint itself.
- ``lookahead = L > 0``: track following. Let ``P`` be the point ``L`` ahead of the centroid's
  projection on the current leg, from the previous waypoint (or the swarm's start) to the current
  one, and no further than the waypoint. Every member steers parallel to ``P - centroid``, so the
  swarm keeps its shape and returns to its planned track after an evasion. The member's target is
  ``p_i + (P - centroid)``.

  A member pushed sideways keeps its offset that way, so a swarm the member mechanism scattered
  stays scattered. With a *rejoin radius* ``R`` (``rejoin_radius``, per swarm; none: infinite) a
  member farther than ``R`` from the centroid keeps only ``R`` of its offset: its target is
  ``P + (R / r) (p_i - centroid)``, ``r = |p_i - centroid|``. It steers back toward the swarm,
  more steeply the farther out it is; the members within ``R`` fly as before.

Waypoint indices point into ``FlightParams.waypoints``; ``first``/``last`` bound each UAV's route
(-1 for no route).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit
from .params import rejoin_radii
from .state import swarm_centroids

__all__ = [
    "capture",
    "capture_reference",
    "route",
    "route_reference",
    "targets",
    "targets_reference",
    "track_heading",
]


@jit
def _centroids(pos, swarm, n_swarms):
    cen = np.zeros((n_swarms, 3))
    cnt = np.zeros(n_swarms)
    for i in range(pos.shape[0]):
        s = swarm[i]
        for a in range(3):
            cen[s, a] += pos[i, a]
        cnt[s] += 1.0
    for s in range(n_swarms):
        if cnt[s] > 0:
            for a in range(3):
                cen[s, a] /= cnt[s]
    return cen


@jit
def _targets_kernel(
    pos, swarm, waypoint, waypoints, first, last, origin, lookahead, rejoin, n_swarms, hold, out
):  # fmt: skip
    _target_rows(
        pos, swarm, waypoint, waypoints, first, last, origin, lookahead, rejoin, hold,
        _centroids(pos, swarm, n_swarms), out,
    )  # fmt: skip


@jit
def _target_rows(
    pos, swarm, waypoint, waypoints, first, last, origin, lookahead, rejoin, hold, cen, out
):  # fmt: skip
    """:func:`_targets_kernel` from the swarms' centroids ``cen`` ``[S, 3]``."""
    for i in range(pos.shape[0]):
        w = waypoint[i]
        if hold[i] and last[i] >= 0 and w == last[i] + 1:
            for a in range(3):  # the route is done: loiter on its last waypoint
                out[i, a] = waypoints[last[i], a]
            continue
        if not (0 <= w <= last[i]):
            out[i, 0] = out[i, 1] = out[i, 2] = np.nan
            continue
        if lookahead[i] <= 0.0:
            for a in range(3):
                out[i, a] = waypoints[w, a]
            continue
        s = swarm[i]
        ax, ay, az = origin[i, 0], origin[i, 1], origin[i, 2]
        if w > first[i]:
            ax, ay, az = waypoints[w - 1, 0], waypoints[w - 1, 1], waypoints[w - 1, 2]
        ux, uy, uz = waypoints[w, 0] - ax, waypoints[w, 1] - ay, waypoints[w, 2] - az
        length = math.sqrt(ux * ux + uy * uy + uz * uz)
        if length <= 0.0:
            for a in range(3):
                out[i, a] = waypoints[w, a]
            continue
        ux, uy, uz = ux / length, uy / length, uz / length
        along = (cen[s, 0] - ax) * ux + (cen[s, 1] - ay) * uy + (cen[s, 2] - az) * uz
        along = min(max(along, 0.0) + lookahead[i], length)
        px, py, pz = ax + along * ux, ay + along * uy, az + along * uz
        ox, oy, oz = pos[i, 0] - cen[s, 0], pos[i, 1] - cen[s, 1], pos[i, 2] - cen[s, 2]
        r = math.sqrt(ox * ox + oy * oy + oz * oz)
        if r > rejoin[i]:  # a straggler: keep only the rejoin radius of its offset
            f = rejoin[i] / r
            out[i, 0], out[i, 1], out[i, 2] = px + f * ox, py + f * oy, pz + f * oz
            continue
        out[i, 0] = pos[i, 0] + px - cen[s, 0]
        out[i, 1] = pos[i, 1] + py - cen[s, 1]
        out[i, 2] = pos[i, 2] + pz - cen[s, 2]


def _holds(hold, n: int) -> np.ndarray:
    return np.zeros(n, np.bool_) if hold is None else np.ascontiguousarray(hold, dtype=np.bool_)


def targets(
    pos, swarm, waypoint, waypoints, first, last, origin, lookahead, n_swarms: int, hold=None,
    rejoin=None,
):  # fmt: skip
    """Homing target ``[N, 3]`` [m] of every UAV; NaN rows where there is none (compiled).

    Args:
        pos: ``[N, 3]`` [m]; swarm: ``[N]``; waypoint, first, last: ``[N]`` route indices.
        waypoints: ``[W, 3]`` [m]; origin: ``[N, 3]`` start of each route [m];
        lookahead: ``[N]`` [m] (0: home on the waypoint itself).
        hold: ``[N]`` bool, or None (no UAV holds): past its last waypoint the UAV homes on it.
        rejoin: ``[N]`` rejoin radius on a track [m] (the module doc), or None (none: inf).
    """
    n = pos.shape[0]
    out = np.empty((n, 3))
    _targets_kernel(
        pos, swarm, waypoint, waypoints.reshape(-1, 3), first, last, origin, lookahead,
        rejoin_radii(rejoin, n), int(n_swarms), _holds(hold, n), out,
    )  # fmt: skip
    return out


def targets_reference(
    pos, swarm, waypoint, waypoints, first, last, origin, lookahead, n_swarms, hold=None,
    rejoin=None,
):  # fmt: skip
    """NumPy oracle of :func:`targets`."""
    n = pos.shape[0]
    live = (waypoint >= 0) & (waypoint <= last)
    held = _holds(hold, n) & (last >= 0) & (waypoint == last + 1)
    if waypoints.shape[0] == 0:
        return np.full((n, 3), np.nan)
    if not live.any():
        return np.where(held[:, None], waypoints[np.maximum(last, 0)], np.nan)
    w = np.where(live, waypoint, 0)
    b = waypoints[w]
    a = np.where((w > first)[:, None], waypoints[np.maximum(w - 1, 0)], origin)
    leg = b - a
    length = np.linalg.norm(leg, axis=1)
    u = leg / np.where(length > 0, length, 1.0)[:, None]
    cen = swarm_centroids(pos, swarm, n_swarms)[swarm]
    along = np.minimum(np.maximum(np.einsum("ij,ij->i", cen - a, u), 0.0) + lookahead, length)
    ahead = a + along[:, None] * u
    follow = pos + ahead - cen
    off = pos - cen
    r = np.linalg.norm(off, axis=1)
    radius = rejoin_radii(rejoin, n)
    out_far = r > radius
    if out_far.any():
        f = np.where(out_far, radius / np.where(out_far, r, 1.0), 1.0)
        follow = np.where(out_far[:, None], ahead + f[:, None] * off, follow)
    direct = (lookahead <= 0) | (length <= 0)
    out = np.where(direct[:, None], b, follow)
    out = np.where(live[:, None], out, np.nan)
    return np.where(held[:, None], waypoints[np.maximum(last, 0)], out)


@jit
def _capture_kernel(pos, swarm, waypoint, waypoints, radius, last, n_swarms, out):
    _capture_rows(
        pos, swarm, waypoint, waypoints, radius, last, _centroids(pos, swarm, n_swarms), out
    )


@jit
def _capture_rows(pos, swarm, waypoint, waypoints, radius, last, cen, out):
    """:func:`_capture_kernel` from the swarms' centroids ``cen`` ``[S, 3]``."""
    for i in range(pos.shape[0]):
        s = swarm[i]
        w = waypoint[i]
        out[i] = w
        if w < 0 or w > last[i]:
            continue
        dx = cen[s, 0] - waypoints[w, 0]
        dy = cen[s, 1] - waypoints[w, 1]
        dz = cen[s, 2] - waypoints[w, 2]
        if math.sqrt(dx * dx + dy * dy + dz * dz) < radius[i]:
            out[i] = w + 1


def capture(pos, swarm, waypoint, waypoints, radius, last, n_swarms: int) -> np.ndarray:
    """Waypoint indices ``[N]`` after capture (compiled).

    Args:
        pos: ``[N, 3]`` positions after the move [m]; swarm: ``[N]`` ids.
        waypoint: ``[N]`` current indices; waypoints: ``[W, 3]`` [m].
        radius: ``[N]`` capture radius [m]; last: ``[N]`` last index of each route.
    """
    out = np.empty_like(waypoint)
    _capture_kernel(
        pos, swarm, waypoint, waypoints.reshape(-1, 3), radius, last, int(n_swarms), out
    )
    return out


def capture_reference(pos, swarm, waypoint, waypoints, radius, last, n_swarms: int) -> np.ndarray:
    """NumPy oracle of :func:`capture`."""
    live = (waypoint >= 0) & (waypoint <= last)
    if waypoints.shape[0] == 0:
        return waypoint.copy()
    cen = swarm_centroids(pos, swarm, n_swarms)[swarm]
    gap = np.linalg.norm(cen - waypoints[np.where(live, waypoint, 0)], axis=1)
    return np.where(live & (gap < radius), waypoint + 1, waypoint)


@jit
def _route_kernel(
    pos, swarm, waypoint, waypoints, first, last, origin, lookahead, rejoin, radius, n_swarms,
    hold, wp_out, tgt,
):  # fmt: skip
    cen = _centroids(pos, swarm, n_swarms)  # once: capture and targets use the same positions
    _capture_rows(pos, swarm, waypoint, waypoints, radius, last, cen, wp_out)
    _target_rows(
        pos, swarm, wp_out, waypoints, first, last, origin, lookahead, rejoin, hold, cen, tgt
    )  # fmt: skip


def route(
    pos, swarm, waypoint, waypoints, first, last, origin, lookahead, radius, n_swarms: int,
    hold=None, rejoin=None,
):  # fmt: skip
    """Capture, then the homing targets of the (possibly advanced) waypoints, in one compiled call.

    The simulator calls this at the start of a step: a waypoint the swarm reached during the last
    step is captured now, and the step homes on the next one.

    Returns:
        ``(waypoint [N], target [N, 3])``.
    """
    wp_out = np.empty_like(waypoint)
    tgt = np.empty((pos.shape[0], 3))
    n = pos.shape[0]
    _route_kernel(
        pos, swarm, waypoint, waypoints.reshape(-1, 3), first, last, origin, lookahead,
        rejoin_radii(rejoin, n), radius, int(n_swarms), _holds(hold, n), wp_out, tgt,
    )  # fmt: skip
    return wp_out, tgt


def route_reference(
    pos, swarm, waypoint, waypoints, first, last, origin, lookahead, radius, n_swarms, hold=None,
    rejoin=None,
):  # fmt: skip
    """NumPy oracle of :func:`route`."""
    wp = capture_reference(pos, swarm, waypoint, waypoints, radius, last, n_swarms)
    return wp, targets_reference(
        pos, swarm, wp, waypoints, first, last, origin, lookahead, n_swarms, hold, rejoin
    )


def track_heading(waypoint: np.ndarray, params) -> np.ndarray:
    """Heading [rad] of each UAV's current route leg ``[N]`` (its last leg once the route is done;
    the current heading is not used, so UAVs without a route get 0 and a meaningless track cost)."""
    first, last = params.waypoint_first, params.waypoint_last
    w = np.clip(waypoint, first, last)
    has = first >= 0
    w = np.where(has, w, 0)
    b = params.waypoints[w]
    a = np.where((w > first)[:, None], params.waypoints[np.maximum(w - 1, 0)], params.route_origin)
    return np.where(has, np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0]), 0.0)
