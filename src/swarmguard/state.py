"""The swarm's state: one frozen record of arrays shaped ``[n_uav, ...]``."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .arrays import Angles, Ids, Positions, Speeds, Vectors

__all__ = ["TRUNCATED_MATES", "TRUNCATED_THREATS", "SwarmState", "swarm_centroids", "velocity"]

#: bits of ``SwarmState.knn_truncated``
TRUNCATED_MATES, TRUNCATED_THREATS = 1, 2


@dataclass(frozen=True, eq=False)
class SwarmState:
    """State of every UAV at one instant.

    Attributes:
        t: time since start [s].
        step: number of integration steps taken.
        pos: positions ``[N, 3]`` in the geographic frame (x east, y north, z up) [m].
        psi: track deflection (heading) angle ``[N]`` [rad], wrapped to (-pi, pi].
        gamma: track inclination (flight-path) angle ``[N]`` [rad].
        speed: flight speed ``[N]`` [m/s] (constant in the seed's model).
        swarm: swarm id ``[N]`` (int64), 0-based.
        waypoint: index into ``FlightParams.waypoints`` of each UAV's current homing target ``[N]``,
            -1 when the swarm has no target.
        partner: the randomly drawn member each UAV follows (seed, following rule) ``[N]``, -1 if none.
        mode: evasion mode in force during the last step ``[N]`` (int8, ``mechanisms.MODES``).
        safety: decision-layer class of the last step ``[N]`` (int8: 0 free, 1 conflict,
            2 emergency; ``safety.FREE`` ...), None when no UAV filters.
        knn_truncated: sensing capacity overflow of the last step ``[N]`` (int8 bit mask):
            ``TRUNCATED_MATES`` (1) when more members of its swarm than ``max_neighbors`` were
            within the detection distance and only the k nearest were sensed,
            ``TRUNCATED_THREATS`` (2) the same for the threat picture. None before the first step.
        off_table: per UAV, the sensed pairs of the last step that the decision layer classed
            free only because their relative state lay off the tables' box ``[N]`` (int64);
            None when no UAV filters.
    """

    t: float
    step: int
    pos: Positions
    psi: Angles
    gamma: Angles
    speed: Speeds
    swarm: Ids
    waypoint: Ids
    partner: Ids
    mode: np.ndarray | None = None
    safety: np.ndarray | None = None
    knn_truncated: np.ndarray | None = None
    off_table: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.pos.shape[0])

    def evolve(self, **changes) -> SwarmState:
        """A copy with some fields replaced (state in, new state out)."""
        return replace(self, **changes)


_new = object.__new__


def _record(
    t,
    step,
    pos,
    psi,
    gamma,
    speed,
    swarm,
    waypoint,
    partner,
    mode,
    safety,
    knn_truncated,
    off_table,
) -> SwarmState:
    """``SwarmState(...)`` with every field given in order, without the frozen dataclass'
    checked assignment of each field (2 µs of a 16 µs step at N = 10); the same record
    (tests/test_state.py)."""
    s = _new(SwarmState)
    s.__dict__.update(
        t=t, step=step, pos=pos, psi=psi, gamma=gamma, speed=speed, swarm=swarm,
        waypoint=waypoint, partner=partner, mode=mode, safety=safety,
        knn_truncated=knn_truncated, off_table=off_table,
    )  # fmt: skip
    return s


def velocity(psi: Angles, gamma: Angles, speed: Speeds | float = 1.0) -> Vectors:
    """Velocity vectors ``[N, 3]`` from heading and path angle: seed eqs (1)–(3).

    ``x' = V cos(gamma) cos(psi)``, ``y' = V cos(gamma) sin(psi)``, ``z' = V sin(gamma)``.
    With the default ``speed=1`` this is the unit direction of flight.
    """
    cg = np.cos(gamma)
    out = np.empty((psi.shape[0], 3))
    out[:, 0] = cg * np.cos(psi)
    out[:, 1] = cg * np.sin(psi)
    out[:, 2] = np.sin(gamma)
    if not (np.isscalar(speed) and speed == 1.0):
        out *= np.asarray(speed, dtype=float).reshape(-1, 1)
    return out


def swarm_centroids(pos: Positions, swarm: Ids, n_swarms: int) -> np.ndarray:
    """Centroid ``[S, D]`` [m] of each swarm's members at ``pos`` ``[N, D]`` (``swarm`` ``[N]`` ids
    in ``[0, S)``); 0 for a swarm without members."""
    counts = np.maximum(np.bincount(swarm, minlength=n_swarms), 1)
    sums = [np.bincount(swarm, weights=pos[:, a], minlength=n_swarms) for a in range(pos.shape[1])]
    return np.stack(sums, axis=1) / counts[:, None]
