"""Per-UAV parameter arrays the kernels read, resolved from a validated scenario.

The scenario (``scenario.py``) speaks per swarm and in user units (degrees, load factors); this record
speaks per UAV and in SI units, so every kernel is a plain loop over UAVs with no look-ups.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

__all__ = ["GRAVITY", "FlightParams"]

#: standard gravity [m/s^2]
GRAVITY = 9.80665


def rejoin_radii(rejoin, n: int) -> np.ndarray:
    """``[N]`` rejoin radii [m] from ``rejoin`` (one value or ``[N]``; None: no UAV has one, inf
    for all)."""
    if rejoin is None:
        return np.full(n, np.inf)
    return np.ascontiguousarray(np.broadcast_to(np.asarray(rejoin, dtype=float), (n,)))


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
        waypoint_first: index of the first waypoint of each UAV's route, -1 if none.
        route_origin: ``[N, 3]`` where each UAV's swarm started: the start of its route's first leg.
        lookahead: track-following lookahead [m]; 0 homes straight at the waypoint.
        mechanism: ``[N]`` int8 evasion mechanism of the UAV's swarm (``mechanisms.MECHANISMS``).
        weights_overall, weights_member: ``[N, R]`` rule weights while evading (seed §5.1).
        extended, evasion: the member mechanism's extended and the evasion distance [m].
        expanded_interval: the member mechanism's expanded minimum interval [m].
        scripted: ``[N]`` bool, a non-cooperative intruder that obeys no rule.
        scripted_rate: its commanded turn rate [rad/s] inside ``scripted_window`` ``[N, 2]`` [s].
        safety_on: ``[N]`` bool, the decision layer filters this UAV's turn command.
        safety_tables: the layer's ``safety.TableSet`` (or one ``safety.SafetyTables`` for every
            pair; None when no swarm filters).
        safety_airframe: ``[N]`` int64, each UAV's airframe index in ``safety_tables`` (None: 0
            for every UAV).
        safety_right_of_way: the decision layer's right of way of cooperative pairs of unequal
            speeds (``safety.stands_on``): the slower UAV leaves the pair to the faster.
        safety_radius: ``[N]`` the separation the decision layer protects [m]
            (``simulation.safety_radius``): the radius its tables are solved for, before
            inflation, and the altitude gap its vertical hold keeps; None: ``collision_radius``.
        guided: ``[N]`` bool, an intruder that follows its waypoints (``intruders.guided_rates``);
            None: none does.
        route_hold: ``[N]`` bool, the UAV's swarm holds (loiters) on its last waypoint once its
            route is done (``waypoints.route``); None: no swarm holds.
        rejoin_radius: ``[N]`` [m] on a track, a member farther than this from its swarm's
            centroid steers back toward it (``waypoints`` module doc); None: no swarm has one.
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
    waypoint_first: np.ndarray
    route_origin: np.ndarray
    lookahead: np.ndarray
    mechanism: np.ndarray
    weights_overall: np.ndarray
    weights_member: np.ndarray
    extended: np.ndarray
    evasion: np.ndarray
    expanded_interval: np.ndarray
    scripted: np.ndarray
    scripted_rate: np.ndarray
    scripted_window: np.ndarray
    safety_on: np.ndarray
    safety_tables: object = None
    safety_airframe: np.ndarray | None = None
    safety_right_of_way: bool = True
    safety_radius: np.ndarray | None = None
    guided: np.ndarray | None = None
    route_hold: np.ndarray | None = None
    rejoin_radius: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.k_psi.shape[0])

    def evolve(self, **changes) -> FlightParams:
        """A copy with some fields replaced (mechanisms change weights and intervals this way)."""
        return replace(self, **changes)

    @cached_property
    def rejoin(self) -> np.ndarray:
        """``[N]`` the rejoin radius of every UAV [m], inf where there is none."""
        return rejoin_radii(self.rejoin_radius, self.n)

    @cached_property
    def any_mechanism(self) -> bool:
        """Whether any swarm flies an evasion mechanism (else the normal weights always apply)."""
        return bool((self.mechanism > 0).any())

    @cached_property
    def any_scripted(self) -> bool:
        """Whether any UAV is a scripted intruder (checked every step)."""
        return bool(self.scripted.any())

    @cached_property
    def any_guided(self) -> bool:
        """Whether any intruder follows waypoints (checked every step)."""
        return self.guided is not None and bool(self.guided.any())

    @cached_property
    def silent_rules(self) -> np.ndarray:
        """``[R]`` bool: rules with weight 0 for every UAV in every schedule its swarm can fly
        (their output cannot matter, so the simulator skips them)."""
        used = self.weights > 0
        used |= (self.weights_overall > 0) & (self.mechanism == 1)[:, None]
        used |= (self.weights_member > 0) & (self.mechanism == 2)[:, None]
        return ~used.any(axis=0)

    def weight(self, rule: str) -> np.ndarray:
        """Column ``[N]`` of the weights for one rule."""
        return self.weights[:, self.rule_names.index(rule)]
