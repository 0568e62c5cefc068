"""Building the world of a validated scenario: the initial :class:`SwarmState` and the per-UAV
:class:`FlightParams` (deterministic in the scenario's seed), and the step schedule.

The decision layer's pair tables are asked of :mod:`swarmguard.safety.tables`, which builds and
caches them; this module only says which airframes they are for.
"""

from __future__ import annotations

import math

import numpy as np

from ..kinematics import gamma_rate_limit, psi_rate_limit, wrap_angle
from ..mechanisms import MECHANISMS
from ..params import FlightParams
from ..rules import RULE_NAMES
from ..rules.following import draw_partners
from ..safety.tables import TableSpec, classed, table_set
from ..state import SwarmState
from .load import lattice_side
from .schema import DistancesConfig, Scenario, SwarmConfig

__all__ = [
    "airframe_turn_rate",
    "airframes",
    "build",
    "protected_radius",
    "schedule",
    "table_spec",
    "table_specs",
]


def _initial_positions(s: SwarmConfig, dim: int, rng: np.random.Generator) -> np.ndarray:
    """Jittered lattice in a square (cube) of side ``spread``: no two start closer than 0.4 spacing."""
    m = lattice_side(s.count, dim)
    h = s.spread / m
    axes = [(np.arange(m) + 0.5) * h - 0.5 * s.spread] * dim
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    pick = grid[rng.permutation(grid.shape[0])[: s.count]]
    pick = pick + rng.uniform(-0.3 * h, 0.3 * h, size=pick.shape)
    pos = np.tile(np.asarray(s.center, dtype=float), (s.count, 1))
    pos[:, :dim] += pick
    return pos


def build(sc: Scenario) -> tuple[SwarmState, FlightParams]:
    """Initial state and per-UAV parameters of a validated scenario (deterministic in its seed)."""
    sim = sc.simulation
    rng = np.random.default_rng([sim.seed, 0xB111])
    dim = 2 if sim.planar else 3
    pos, psi, swarm, wp, wp_last, wps = [], [], [], [], [], []
    per_uav: dict[str, list] = {
        k: []
        for k in (
            "k_psi k_gamma psi_rate_max gamma_rate_max gamma_max detection min_interval "
            "collision_radius capture_radius speed lookahead extended evasion expanded_interval"
        ).split()
    }
    weights, w_overall, w_member, mech, first_wp, origin = [], [], [], [], [], []
    for sid, s in enumerate(sc.swarms):
        n, u, d = s.count, s.uav, s.distances
        pos.append(_initial_positions(s, dim, rng))
        psi.append(np.radians(s.heading_deg + rng.uniform(-1, 1, n) * s.heading_spread_deg))
        swarm.append(np.full(n, sid, dtype=np.int64))
        first = len(wps)
        wps.extend(list(map(list, s.waypoints)))
        wp.append(np.full(n, first if s.waypoints else -1, dtype=np.int64))
        first_wp.append(np.full(n, first if s.waypoints else -1, dtype=np.int64))
        origin.append(np.tile(np.asarray(s.center, dtype=float), (n, 1)))
        wp_last.append(np.full(n, len(wps) - 1 if s.waypoints else -1, dtype=np.int64))
        values = {
            "k_psi": u.k_psi,
            "k_gamma": u.k_gamma,
            "psi_rate_max": airframe_turn_rate(u),
            "gamma_rate_max": gamma_rate_limit(u.speed, u.load_factor_pitch, u.min_turn_radius),
            "gamma_max": math.radians(u.max_path_angle_deg),
            "detection": d.detection,
            "min_interval": d.min_interval,
            "collision_radius": d.collision_radius,
            "capture_radius": s.capture_radius,
            "speed": u.speed,
            "lookahead": s.lookahead,
            "extended": d.extended,
            "evasion": d.evasion,
            "expanded_interval": d.expanded_interval,
        }
        for k, v in values.items():
            per_uav[k].append(np.full(n, float(v)))
        weights.append(np.tile([getattr(s.weights, r) for r in RULE_NAMES], (n, 1)))
        w_overall.append(np.tile([getattr(s.weights_overall, r) for r in RULE_NAMES], (n, 1)))
        w_member.append(np.tile([getattr(s.weights_member, r) for r in RULE_NAMES], (n, 1)))
        mech.append(np.full(n, MECHANISMS.index(s.mechanism), dtype=np.int8))
    # intruders: one-UAV groups after the swarms, no rule weights, a scripted turn-rate schedule
    # or a path of waypoints (intruders.guided_rates: their route is a group-of-one route)
    base = DistancesConfig()
    scripted, rate, window = [np.zeros(sc.n_uav - len(sc.intruders), bool)], [], []
    guided = [np.zeros(sc.n_uav - len(sc.intruders), bool)]
    hold = [np.full(s.count, s.hold, bool) for s in sc.swarms] + [np.zeros(len(sc.intruders), bool)]
    for k, it in enumerate(sc.intruders):
        sid = len(sc.swarms) + k
        pos.append(np.asarray([it.start], dtype=float))
        psi.append(np.radians([it.heading_deg]))
        swarm.append(np.array([sid], dtype=np.int64))
        first = len(wps) if it.waypoints else -1
        wps.extend(list(map(list, it.waypoints)))
        wp.append(np.array([first]))
        wp_last.append(np.array([len(wps) - 1 if it.waypoints else -1]))
        first_wp.append(np.array([first]))
        origin.append(np.asarray([it.start], dtype=float))
        guided.append(np.array([bool(it.waypoints)]))
        path = bool(it.waypoints) and not sim.planar
        values = {
            "k_psi": 1.0, "k_gamma": 1.0,
            "psi_rate_max": math.radians(abs(it.turn_rate_deg_s)) if it.waypoints else 10.0,
            "gamma_rate_max": math.radians(it.climb_rate_deg_s) if path else 10.0,
            "gamma_max": math.radians(it.max_path_angle_deg) if path else 0.0,
            "detection": base.detection, "min_interval": base.min_interval,
            "collision_radius": it.collision_radius, "capture_radius": it.capture,
            "speed": it.speed, "lookahead": 0.0, "extended": base.extended,
            "evasion": base.evasion, "expanded_interval": base.expanded_interval,
        }  # fmt: skip
        for key, v in values.items():
            per_uav[key].append(np.array([float(v)]))
        for table in (weights, w_overall, w_member):
            table.append(np.zeros((1, len(RULE_NAMES))))
        mech.append(np.zeros(1, dtype=np.int8))
        scripted.append(np.ones(1, bool))
        rate.append(0.0 if it.waypoints else math.radians(it.turn_rate_deg_s))
        end = math.inf if it.turn_end is None else it.turn_end
        window.append([0.0, 0.0] if it.waypoints else [it.turn_start, end])
    n_members = sc.n_uav - len(sc.intruders)
    scripted_rate = np.concatenate([np.zeros(n_members), np.asarray(rate, dtype=float)])
    scripted_window = np.concatenate(
        [np.zeros((n_members, 2)), np.asarray(window, dtype=float).reshape(-1, 2)]
    )
    arr = {k: np.concatenate(v) for k, v in per_uav.items()}
    swarm_ids = np.concatenate(swarm)
    n_total = swarm_ids.size
    state = SwarmState(
        t=0.0,
        step=0,
        pos=np.concatenate(pos),
        psi=wrap_angle(np.concatenate(psi)),
        gamma=np.zeros(n_total),
        speed=arr.pop("speed"),
        swarm=swarm_ids,
        waypoint=np.concatenate(wp),
        partner=draw_partners(swarm_ids, sim.seed, 0),
    )
    params = FlightParams(
        dt=float(sim.dt),
        planar=bool(sim.planar),
        max_neighbors=int(sim.max_neighbors),
        follow_redraw_steps=_steps_of(sim.follow_redraw, sim),
        seed=int(sim.seed),
        n_swarms=len(sc.swarms) + len(sc.intruders),
        rule_names=RULE_NAMES,
        weights=np.concatenate(weights).astype(float),
        waypoints=np.asarray(wps, dtype=float).reshape(-1, 3),
        waypoint_last=np.concatenate(wp_last),
        waypoint_first=np.concatenate(first_wp),
        route_origin=np.concatenate(origin),
        mechanism=np.concatenate(mech),
        weights_overall=np.concatenate(w_overall).astype(float),
        weights_member=np.concatenate(w_member).astype(float),
        scripted=np.concatenate(scripted),
        scripted_rate=scripted_rate,
        scripted_window=scripted_window,
        safety_on=_safety_on(sc),
        safety_tables=_tables(sc),
        safety_airframe=airframes(sc)[1],
        safety_right_of_way=sc.simulation.safety_right_of_way,
        safety_radius=None if sim.safety_radius is None else np.full(n_total, sim.safety_radius),
        guided=np.concatenate(guided),
        route_hold=np.concatenate(hold) if any(s.hold for s in sc.swarms) else None,
        rejoin_radius=_rejoin_radii(sc),
        **arr,
    )
    return state, params


def _rejoin_radii(sc) -> np.ndarray | None:
    """``[N]`` each UAV's rejoin radius [m] (inf: none; intruders none), or None if no swarm has
    one."""
    if all(s.rejoin_radius is None for s in sc.swarms):
        return None
    r = [
        np.full(s.count, np.inf if s.rejoin_radius is None else s.rejoin_radius) for s in sc.swarms
    ]
    return np.concatenate([*r, np.full(len(sc.intruders), np.inf)])


def _steps_of(interval: float, sim) -> int:
    """An interval [s] in whole steps, at least 1; one longer than the run counts as the run's
    length plus one (it never comes round), so 1e308 does not overflow."""
    cap = sim.duration / sim.dt + 1.0
    return max(1, round(min(interval / sim.dt, cap)))


def schedule(sc: Scenario) -> tuple[int, int, int]:
    """``(n_steps, record_every, metrics_every)`` in steps, from the scenario's times."""
    sim = sc.simulation
    n_steps = max(1, round(sim.duration / sim.dt))  # finite: load's budget checks it
    record_every = _steps_of(sim.record_interval, sim)
    metrics_every = _steps_of(sim.metrics_interval or sim.dt, sim)
    return n_steps, record_every, metrics_every


def airframe_turn_rate(u) -> float:
    """The turn-rate bound [rad/s] of an airframe table (``schema.UAVConfig``), seed eq. (7)."""
    return psi_rate_limit(u.speed, u.max_roll_deg, u.load_factor_yaw, u.min_turn_radius)


def airframes(sc: Scenario) -> tuple[list[tuple[float, float, float | None]], np.ndarray]:
    """The distinct airframes of a scenario and each UAV's index among them (``[N]`` int64).

    An airframe is ``(speed [m/s], turn-rate bound [rad/s], climb [m/s] or None when planar)``;
    ``climb`` is the largest vertical speed V sin γmax. Swarm members have their airframe's bound
    (seed eq. 7). An intruder obeys no rule and the swarm cannot know its script, so it is taken
    to turn at least as hard as the most agile swarm airframe of the scenario, or its own bound if
    that is larger (a conservative cover); it climbs only if it follows 3-D waypoints.
    """
    planar = sc.simulation.planar
    agile = max(airframe_turn_rate(s.uav) for s in sc.swarms)
    keys: list[tuple[float, float, float | None]] = []
    for s in sc.swarms:
        climb = None if planar else s.uav.speed * math.sin(math.radians(s.uav.max_path_angle_deg))
        keys += [(float(s.uav.speed), float(airframe_turn_rate(s.uav)), climb)] * s.count
    for it in sc.intruders:
        climb = None
        if not planar:
            path = bool(getattr(it, "waypoints", None))
            angle = getattr(it, "max_path_angle_deg", 0.0) if path else 0.0
            climb = it.speed * math.sin(math.radians(angle))
        turn = max(agile, abs(math.radians(it.turn_rate_deg_s)))
        keys.append((float(it.speed), float(turn), climb))
    labels = sorted(set(keys), key=lambda k: (k[0], k[1], -1.0 if k[2] is None else k[2]))
    index = {k: a for a, k in enumerate(labels)}
    return labels, np.array([index[k] for k in keys], dtype=np.int64)


def table_specs(sc: Scenario) -> tuple[dict[tuple[int, int], TableSpec], list]:
    """The pair games the decision layer's tables are solved for: ``(a, b)`` → the spec for a UAV
    of airframe ``a`` (one that filters) against one of airframe ``b`` (any airframe present),
    with the airframes of :func:`airframes`. Empty if no swarm filters.

    Every sensed pair (i, j) is filtered on the table of (airframe of i, airframe of j): mates on
    their own airframe's table, a faster intruder on its own. The radius is the protected one
    (:func:`protected_radius`: ``simulation.safety_radius``, by default the scenario's largest
    collision radius), inflated by ``simulation.safety_margin`` and by at least one grid cell's
    diagonal (``safety.tables.table_radius``). With ``simulation.safety_speed_classes`` > 0 each
    spec is replaced by its class (``safety.tables.classed``): one conservative table for every
    pair of airframes in the class (a class that holds a single pair keeps its exact spec,
    :func:`_share`). Off the plane, pairs at least
    :func:`~swarmguard.safety.vertical_clearance` apart in altitude (from both airframes' climb)
    are free.
    """
    labels, index = airframes(sc)
    sim = sc.simulation
    radius = protected_radius(sc)
    filtering = {int(a) for a, on in zip(index, _safety_on(sc), strict=True) if on}
    specs = {}
    for a in sorted(filtering):
        va, ua, ca = labels[a]
        for b, (vb, ub, cb) in enumerate(labels):
            spec = TableSpec(
                va=va, ua=ua, vb=vb, ub=ub, radius=radius, n=sim.safety_grid,
                preset=sim.safety_preset, margin=sim.safety_margin, climb=ca,
                climb_b=None if cb == ca else cb,
            )  # fmt: skip
            specs[(a, b)] = spec
    return _share(specs, sim.safety_speed_classes), labels


def _share(specs: dict[tuple[int, int], TableSpec], width: float) -> dict:
    """``specs`` with each spec replaced by its speed class (``safety.tables.classed``) where the
    class covers more than one of them; a class that covers a single exact spec keeps it.

    A class table is there to let several airframe pairs share one table, and it pays for that in
    conservatism: the speeds vary at will inside their bands, so even two UAVs of one speed flying
    side by side look as if they were closing. Where no other pair shares the class, that cost
    buys nothing (traced in issue 12: with 10 m protected, two 20 m/s UAVs of two swarms were held
    parallel 24.6 m abeam on the band table's victory boundary for the whole trace, 42-130 s;
    docs/model.md §10)."""
    if width == 0:
        return specs
    cls = {key: classed(spec, width) for key, spec in specs.items()}
    members: dict[TableSpec, set[TableSpec]] = {}
    for key, spec in specs.items():
        members.setdefault(cls[key], set()).add(spec)
    return {key: cls[key] if len(members[cls[key]]) > 1 else spec for key, spec in specs.items()}


def protected_radius(sc: Scenario) -> float:
    """The separation the decision layer protects [m]: ``simulation.safety_radius``, or the
    scenario's largest collision radius when it is not set (``load`` checks it is no smaller)."""
    if sc.simulation.safety_radius is not None:
        return float(sc.simulation.safety_radius)
    return float(
        max([s.distances.collision_radius for s in sc.swarms]
            + [i.collision_radius for i in sc.intruders])
    )  # fmt: skip


def table_spec(sc: Scenario) -> TableSpec | None:
    """The first of :func:`table_specs` (the first filtering airframe against itself: its mates'
    table), or None if no swarm filters."""
    specs, _ = table_specs(sc)
    if not specs:
        return None
    a = min(a for a, _ in specs)
    return specs[(a, a)]


def _safety_on(sc: Scenario) -> np.ndarray:
    return np.concatenate(
        [np.full(s.count, s.safety == "filter") for s in sc.swarms]
        + [np.zeros(len(sc.intruders), bool)]
    )


def _tables(sc: Scenario):
    specs, labels = table_specs(sc)
    return table_set(specs, len(labels), tuple(labels)) if specs else None
