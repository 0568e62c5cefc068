"""Monte-Carlo pair campaigns: a UAV against an adversarial pursuer, with and without the safety filter.

Two campaigns share one question: does a UAV that starts in its victory domain stay out of the
collision region when the decision layer filters it, whatever the other does?

- :func:`pair_campaign` integrates the relative (air3D) dynamics directly: the game as the tables
  see it.
- :func:`simulator_campaign` flies the encounters through the full simulator
  (:func:`swarmguard.simulate.step`): kinematics with their manoeuvre limits, the flight rules, the
  sensing, the decision layer as wired for users, and an intruder steered each step by a pursuer
  policy (:data:`PURSUERS`).

The relative campaign:

Each encounter starts at a random relative state (air3D coordinates) inside the victory domain. The
UAV's rule command is straight flight (turn rate 0); with ``safety=True`` the decision layer
(:func:`swarmguard.safety.filter_rates_air3d`) filters it. The other UAV pursues adversarially: it plays the
worst-case disturbance ``d* = argmin_d ∇V·f`` of the same table, within its turn-rate bound. The
relative dynamics are integrated with explicit Euler in time, and an encounter fails when the pair
comes inside the collision radius.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..kinematics import wrap_angle
from ..reach.interpolate import gradient, interpolate
from ..safety import SafetyTables, filter_rates_air3d, relative_states

__all__ = [
    "PURSUERS",
    "CampaignResult",
    "SimulatorCampaign",
    "campaign_case",
    "pair_campaign",
    "pursuer_rates",
    "run_campaigns",
    "simulator_campaign",
]

#: how the intruder steers: worst case for the victory table (against an optimal evader), for the
#: no-manoeuvre table (against a UAV that holds its course), or pure pursuit of the UAV
PURSUERS = ("victory", "conflict", "pursuit")


@dataclass(frozen=True, eq=False)
class CampaignResult:
    """Per encounter: the start state ``[M, 3]``, its start value, whether it collided, and the
    closest approach [m]."""

    start: np.ndarray
    start_value: np.ndarray
    collided: np.ndarray
    closest: np.ndarray


def pair_campaign(
    tables: SafetyTables,
    n: int = 1000,
    seed: int = 0,
    duration: float = 6.0,
    dt: float = 0.01,
    safety: bool = True,
    margin: float = 0.5,
    collision_radius: float | None = None,
) -> CampaignResult:
    """Fly ``n`` pair encounters from random states with V ≥ ``margin`` (see the module doc).

    ``collision_radius`` (default: the tables' radius) is what counts as a collision. Tables built
    for a slightly larger radius give the filter a margin against the grid's discretisation error.
    """
    rc = tables.victory.radius if collision_radius is None else float(collision_radius)
    dyn, dom = tables.dynamics, tables.victory
    g = dom.grid
    rng = np.random.default_rng(seed)
    starts = []
    while sum(len(s) for s in starts) < n:
        cand = rng.uniform(g.lo, g.hi, (4 * n, 3))
        cand[:, :2] *= 0.7  # well inside the box, so the pair stays on the table
        v = interpolate(g, dom.values, cand)
        starts.append(cand[v >= margin])
    x = np.concatenate(starts)[:n]
    v0 = interpolate(g, dom.values, x)
    grad_table = gradient(g, dom.values)
    collided = np.zeros(n, dtype=bool)
    closest = np.hypot(x[:, 0], x[:, 1])
    zeros3 = np.zeros((n, 3))
    for _ in range(round(duration / dt)):
        # the evader at the origin heading east; the other at its relative state
        u = np.zeros(n)
        if safety:
            pos = np.concatenate([zeros3, np.c_[x[:, 0], x[:, 1], np.zeros(n)]])
            psi = np.concatenate([np.zeros(n), x[:, 2]])
            nbr = np.concatenate([np.arange(n, 2 * n), np.full(n, -1)])[:, None]
            u = filter_rates_air3d(tables, pos, psi, nbr, np.zeros(2 * n), dt)[0][:n]
        # off the table the pursuer plays the box edge's d* (the pair is free there anyway)
        p = interpolate(g, grad_table, x, outside="clamp")
        d = -np.sign((p * dyn.disturbance_jacobian(x)[..., 0]).sum(-1)) * dyn.d_max[0]
        xdot = dyn.open_loop(x) + dyn.control_jacobian(x)[..., 0] * u[:, None]
        xdot = xdot + dyn.disturbance_jacobian(x)[..., 0] * d[:, None]
        x = x + dt * xdot
        x[:, 2] = np.mod(x[:, 2], 2 * np.pi)
        r = np.hypot(x[:, 0], x[:, 1])
        closest = np.minimum(closest, r)
        collided |= r < rc
    return CampaignResult(np.concatenate(starts)[:n], v0, collided, closest)


def pursuer_rates(
    policy: str,
    tables: SafetyTables,
    grads: tuple[np.ndarray, np.ndarray],
    pos: np.ndarray,
    psi: np.ndarray,
    uav: np.ndarray,
    other: np.ndarray,
    bound: float,
    dt: float,
) -> np.ndarray:
    """Turn rates [rad/s] ``[M]`` of the pursuers ``other`` against the UAVs ``uav`` (index arrays).

    ``"victory"`` and ``"conflict"`` play ``d* = argmin_d ∇W·f = −bound·sign(∂W/∂ψ_r)`` with W the
    victory or the no-manoeuvre table (``grads``: their gradients ``[..., 3]``), where the pair's
    relative state lies on the table and ``∂W/∂ψ_r ≠ 0``; elsewhere, and for ``"pursuit"``, the
    pursuer turns as fast as it may toward the line of sight to its UAV.
    """
    if policy not in PURSUERS:
        raise ValueError(f"expected a pursuer in {PURSUERS}, got {policy!r}")
    los = np.arctan2(pos[uav, 1] - pos[other, 1], pos[uav, 0] - pos[other, 0])
    err = wrap_angle(los - psi[other])
    rate = np.clip(err / dt, -bound, bound)
    if policy == "pursuit":
        return rate
    nbr = np.full((pos.shape[0], 1), -1, dtype=np.int64)
    nbr[uav, 0] = other
    x = relative_states(pos, psi, nbr)[uav, 0]  # the pursuer in its UAV's frame
    g = tables.victory.grid
    on = (x[:, 0] >= g.lo[0]) & (x[:, 0] <= g.hi[0]) & (x[:, 1] >= g.lo[1]) & (x[:, 1] <= g.hi[1])
    table = grads[0] if policy == "victory" else grads[1]
    p_psi = np.zeros(uav.size)
    if on.any():
        p_psi[on] = interpolate(g, table, x[on])[:, 2]
    return np.where(on & (p_psi != 0), -bound * np.sign(p_psi), rate)


@dataclass(frozen=True, eq=False)
class SimulatorCampaign:
    """One simulator campaign, per encounter ``[M]``: the start's relative state ``[M, 3]`` (air3D,
    the intruder in the UAV's frame), altitude gap [m], start values of the victory table V and the
    no-manoeuvre table C, the closest 3-D approach [m], whether it came inside the collision
    radius; and the decision layer's class counts over the run (free, conflict, emergency)."""

    safety: str
    pursuer: str
    start: np.ndarray
    dz: np.ndarray
    start_value: np.ndarray
    start_conflict: np.ndarray
    closest: np.ndarray
    collided: np.ndarray
    class_counts: np.ndarray
    collision_radius: float

    def row(self) -> dict:
        return {
            "safety": self.safety,
            "pursuer": self.pursuer,
            "encounters": int(self.collided.size),
            "collided": int(self.collided.sum()),
            "closest_m": float(self.closest.min()),
            "median_closest_m": float(np.median(self.closest)),
            "uav_steps_conflict": int(self.class_counts[1]),
            "uav_steps_emergency": int(self.class_counts[2]),
        }


def _campaign_scenario(n, safety, speed, turn_bound, starts, dz, heading, spacing, sim):
    from ..scenario import parse_scenario

    side = math.ceil(math.sqrt(n))
    zero = {r: 0.0 for r in ("cohesion", "following", "dispersion", "alliance", "evasion")}
    swarms, intruders = [], []
    for m in range(n):
        cx, cy = spacing * (m % side), spacing * (m // side)
        h = heading[m]
        ch, sh = math.cos(h), math.sin(h)
        xr, yr, pr = starts[m]
        swarms.append({
            "name": f"uav{m}", "count": 1, "spread": 0.0, "center": [cx, cy, 100.0],
            "heading_deg": math.degrees(h), "safety": safety,
            "waypoints": [[cx + 0.45 * spacing * ch, cy + 0.45 * spacing * sh, 100.0]],
            "uav": {"speed": speed}, "weights": {**zero, "homing": 1.0},
        })  # fmt: skip
        intruders.append({
            "name": f"pursuer{m}", "speed": speed, "turn_rate_deg_s": math.degrees(turn_bound),
            "start": [cx + ch * xr - sh * yr, cy + sh * xr + ch * yr, 100.0 + dz[m]],
            "heading_deg": math.degrees(h + pr),
        })  # fmt: skip
    raw = {"name": "campaign", "simulation": sim, "swarms": swarms, "intruders": intruders}
    return parse_scenario(raw, "campaign")


def simulator_campaign(
    n: int = 1000,
    pursuer: str = "victory",
    safety: str = "filter",
    seed: int = 0,
    duration: float = 20.0,
    dt: float = 0.05,
    speed: float = 20.0,
    altitude_gap: float = 0.0,
    safety_grid: int = 41,
    safety_margin: float = 2.0,
    start_margin: float = 0.5,
    progress: Callable[[int, int], None] | None = None,
) -> SimulatorCampaign:
    """Fly ``n`` pair encounters through the full simulator, all at once (one world, the pairs
    kilometres apart so that no pair senses another).

    Each UAV homes on a waypoint straight ahead (homing alone: no other rule would steer it) with
    ``safety`` "filter" or "off"; its intruder has the same speed and the UAV's turn-rate bound, and
    is steered every step by ``pursuer`` (:func:`pursuer_rates`). Starts are drawn uniformly over
    the safety tables' box, kept where the UAV is in its victory domain (V ≥ ``start_margin``) and
    in the no-manoeuvre conflict set (C < 0: holding its course, it can be caught). The draw
    depends only on ``seed``, so "filter" and "off" fly the same encounters. ``altitude_gap`` > 0
    flies the campaign in 3-D with the intruder's altitude offset uniform in ±``altitude_gap`` [m].
    """
    from ..safety.tables import pair_tables
    from ..scenario import UAVConfig, airframe_turn_rate, build, table_spec
    from ..simulate import step

    if safety not in ("filter", "off"):
        raise ValueError(f"expected safety 'filter' or 'off', got {safety!r}")
    if pursuer not in PURSUERS:
        raise ValueError(f"expected a pursuer in {PURSUERS}, got {pursuer!r}")
    if n < 1 or duration <= 0 or dt <= 0 or altitude_gap < 0:
        raise ValueError(
            f"expected n >= 1, duration > 0, dt > 0, altitude_gap >= 0, got {n}, {duration}, "
            f"{dt}, {altitude_gap}"
        )
    planar = altitude_gap == 0
    sim = {"duration": duration, "dt": dt, "seed": seed, "safety_grid": safety_grid,
           "safety_margin": safety_margin, "planar": planar,
           "record_interval": duration}  # fmt: skip
    # the tables the UAV would use (the same for "off": the starts and the pursuer need them)
    bound = airframe_turn_rate(UAVConfig(speed=float(speed)))  # the default airframe's bound
    probe = _campaign_scenario(1, "filter", speed, bound, [(100.0, 0.0, math.pi)], [0.0], [0.0],
                               2000.0, sim)  # fmt: skip
    tables = pair_tables(table_spec(probe))
    g = tables.victory.grid
    rng = np.random.default_rng([seed, 0xCA4])
    got: list[np.ndarray] = []
    while sum(len(a) for a in got) < n:
        cand = rng.uniform(g.lo, g.hi, (8 * n, 3))
        cand[:, :2] *= 0.6  # inside the box, so the pair starts well on the table
        v = interpolate(g, tables.victory.values, cand)
        c = interpolate(g, tables.conflict, cand)
        got.append(cand[(v >= start_margin) & (c < 0)])
    starts = np.concatenate(got)[:n]
    heading = rng.uniform(-math.pi, math.pi, n)
    dz = rng.uniform(-altitude_gap, altitude_gap, n) if not planar else np.zeros(n)
    sc = _campaign_scenario(n, safety, speed, bound, starts, dz, heading, 2000.0, sim)
    state, params = build(sc)
    uav, other = np.arange(n), np.arange(n, 2 * n)
    grads = (gradient(g, tables.victory.values), gradient(g, tables.conflict))
    rc = sc.swarms[0].distances.collision_radius
    closest = np.linalg.norm(state.pos[other] - state.pos[uav], axis=1)
    counts = np.zeros(3, dtype=np.int64)
    steps = round(duration / dt)
    rate = params.scripted_rate.copy()
    for k in range(steps):
        rate[other] = pursuer_rates(pursuer, tables, grads, state.pos, state.psi, uav, other,
                                    bound, dt)  # fmt: skip
        params = params.evolve(scripted_rate=rate.copy())
        state = step(state, params)
        closest = np.minimum(closest, np.linalg.norm(state.pos[other] - state.pos[uav], axis=1))
        if state.safety is not None:
            counts += np.bincount(state.safety[uav], minlength=3)
        if progress is not None:
            progress(k + 1, steps)
    v0 = interpolate(g, tables.victory.values, starts)
    c0 = interpolate(g, tables.conflict, starts)
    return SimulatorCampaign(
        safety, pursuer, starts, dz, v0, c0, closest, closest < rc, counts, float(rc)
    )


def campaign_case(payload: tuple) -> SimulatorCampaign:
    """One campaign of :func:`run_campaigns` (a case of the sweep engine): ``payload = (n,
    pursuer, safety, seed, duration, altitude_gap)``."""
    n, policy, safety, seed, duration, altitude_gap = payload
    return simulator_campaign(n, policy, safety, seed, duration, altitude_gap=altitude_gap)


def run_campaigns(
    n: int = 1000,
    pursuers: tuple[str, ...] = PURSUERS,
    seed: int = 0,
    duration: float = 20.0,
    altitude_gap: float = 0.0,
    progress: Callable[[int, int, str], None] | None = None,
    scheduler: str | None = "serial",
    workers: int | None = None,
) -> list[SimulatorCampaign]:
    """:func:`simulator_campaign` for every pursuer, with the filter and without, on the same draw
    of encounters; ``progress(done, total, label)`` after each campaign. The campaigns are cases
    of the sweep engine (:func:`swarmguard.sweep.map_values`): a plain loop by default, or a Dask
    cluster (``scheduler=None``: a local one of ``workers``; or an address)."""
    from ..sweep import map_values

    payloads = [
        (n, policy, safety, seed, duration, altitude_gap)
        for policy in pursuers
        for safety in ("filter", "off")
    ]

    def tick(done: int, total: int) -> None:
        if progress is not None:
            _, policy, safety, *_ = payloads[done - 1]
            progress(done, total, f"{policy} / {safety}")

    return map_values(campaign_case, payloads, scheduler, workers, tick)
