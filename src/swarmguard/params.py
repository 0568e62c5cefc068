"""Per-UAV parameter arrays the kernels read, resolved from a validated scenario.

The scenario (``scenario.py``) speaks per swarm and in user units (degrees, load factors); this record
speaks per UAV and in SI units, so every kernel is a plain loop over UAVs with no look-ups.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

__all__ = ["GRAVITY", "FlightParams"]

#: standard gravity [m/s^2]
GRAVITY = 9.80665


@dataclass(frozen=True, eq=False)
class FlightParams:
    """Everything one simulator step needs besides the state.

    Arrays are ``[N]`` unless noted. Angles in rad, rates in rad/s, distances in m.

    Attributes:
        dt: integration step [s].
        planar: vertical motion off (z fixed, gamma = 0).
        max_neighbors: k, the number of nearest members each UAV senses (within ``detection``).
        follow_redraw_steps: the following rule's random partner is redrawn every this many steps.
        seed: master seed; every random draw of a run derives from it.
        n_swarms: number of swarms (swarm ids are 0 .. n_swarms - 1).
        rule_names: names of the flight rules, in the order of the columns of ``weights``.
        weights: rule weights ``[N, R]`` (seed eqs 8–9).
        k_psi, k_gamma: proportional gains of eqs (6)–(7) [1/s].
        psi_rate_max, gamma_rate_max: manoeuvre limits on the angular rates [rad/s].
        gamma_max: bound on the path angle [rad].
        detection: sensing radius for cohesion, following and alliance [m].
        min_interval: dispersion acts on members closer than this [m].
        collision_radius: two UAVs closer than this have collided [m].
        waypoints: all homing targets ``[W, 3]`` [m].
        waypoint_last: index in ``waypoints`` of the last target of each UAV's swarm, -1 if none.
        capture_radius: a waypoint counts as reached inside this distance [m].
    """

    dt: float
    planar: bool
    max_neighbors: int
    follow_redraw_steps: int
    seed: int
    n_swarms: int
    rule_names: tuple[str, ...]
    weights: np.ndarray
    k_psi: np.ndarray
    k_gamma: np.ndarray
    psi_rate_max: np.ndarray
    gamma_rate_max: np.ndarray
    gamma_max: np.ndarray
    detection: np.ndarray
    min_interval: np.ndarray
    collision_radius: np.ndarray
    waypoints: np.ndarray
    waypoint_last: np.ndarray
    capture_radius: np.ndarray

    @property
    def n(self) -> int:
        return int(self.k_psi.shape[0])

    def evolve(self, **changes) -> FlightParams:
        """A copy with some fields replaced (mechanisms change weights and intervals this way)."""
        return replace(self, **changes)

    def weight(self, rule: str) -> np.ndarray:
        """Column ``[N]`` of the weights for one rule."""
        return self.weights[:, self.rule_names.index(rule)]
