"""One swarm of identical members as the simulator flies it: the case analysed, its flat state
vector and its closed-loop dynamics (the field the numeric analysis solves and differentiates).

State vectors are flat: planar ``[x (N), y (N), psi (N)]``; 3-D ``[x, y, z, psi, gamma]`` (m, rad).
Rates are per second.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..kinematics import unit_velocity, wrap_angle
from ..metrics import swarm_scale
from ..params import FlightParams
from ..scenario import Scenario, ScenarioError, build, parse_scenario
from ..simulate import step
from ..state import SwarmState
from .closed_form import PairAnalysis, pair_analysis

__all__ = [
    "ANALYSED_RULES",
    "StabilityCase",
    "case",
    "case_from_scenario",
    "comoving_field",
    "vector_field",
]

#: the rules the analysis keeps; homing and evasion break the symmetry (a goal, a threat) and are
#: set aside (their weights are set to 0, with a note)
ANALYSED_RULES = ("cohesion", "following", "dispersion", "alliance")
_SET_ASIDE = ("homing", "evasion")


@dataclass(frozen=True, eq=False)
class StabilityCase:
    """One swarm of identical members, as the simulator flies it, ready to be analysed.

    Attributes:
        scenario: the validated one-swarm scenario the case was built from (homing and evasion
            weights 0, no route, no mechanism, no safety filter).
        template: a :class:`SwarmState` to write trial states into.
        params: the simulator's :class:`FlightParams`.
        notes: what was set aside to make the case (one line each).
    """

    scenario: Scenario
    template: SwarmState
    params: FlightParams
    notes: tuple = ()

    @property
    def n(self) -> int:
        return self.template.n

    @property
    def planar(self) -> bool:
        return bool(self.params.planar)

    @property
    def speed(self) -> float:
        return float(self.template.speed[0])

    @property
    def k_psi(self) -> float:
        return float(self.params.k_psi[0])

    @property
    def k_gamma(self) -> float:
        return float(self.params.k_gamma[0])

    def weight(self, rule: str) -> float:
        return float(self.params.weight(rule)[0])

    def pair(self) -> PairAnalysis:
        """:func:`pair_analysis` with this case's parameters."""
        p = self.params
        return pair_analysis(
            self.speed, self.k_psi, self.k_gamma, self.weight("cohesion"),
            self.weight("following"), self.weight("alliance"), self.weight("dispersion"),
            float(p.min_interval[0]), float(p.detection[0]), float(p.psi_rate_max[0]),
            self.planar, float(p.collision_radius[0]),
        )  # fmt: skip

    def pack(self, state: SwarmState) -> np.ndarray:
        """Flat state vector of ``state`` (see the module docstring)."""
        if self.planar:
            return np.concatenate([state.pos[:, 0], state.pos[:, 1], state.psi])
        return np.concatenate([state.pos.T.ravel(), state.psi, state.gamma])

    def unpack(self, x: np.ndarray) -> SwarmState:
        """The template with the positions and angles of ``x``."""
        n = self.n
        pos = self.template.pos.copy()
        if self.planar:
            pos[:, 0], pos[:, 1] = x[:n], x[n : 2 * n]
            return self.template.evolve(pos=pos, psi=np.asarray(x[2 * n :], float).copy())
        pos[:] = x[: 3 * n].reshape(3, n).T
        return self.template.evolve(
            pos=pos, psi=np.asarray(x[3 * n : 4 * n], float).copy(), gamma=x[4 * n :].copy()
        )

    @property
    def dim(self) -> int:
        return (3 if self.planar else 5) * self.n


def case_from_scenario(
    sc: Scenario, swarm: int = 0, count: int | None = None, max_neighbors: int | None = None
) -> StabilityCase:
    """The case of one swarm of a scenario (its airframe, distances, weights and N).

    The analysis is of the swarm's own relative motion, so what breaks its symmetry is set aside:
    the route and homing (a goal), evasion, the mechanisms and the safety filter (threats), the
    other swarms and the intruders. Each thing set aside is listed in ``notes``.
    """
    if not 0 <= swarm < len(sc.swarms):
        raise ScenarioError("--swarm", swarm, f"a swarm index in 0..{len(sc.swarms) - 1}")
    raw = sc.model_dump(exclude={"defaults"})
    s = raw["swarms"][swarm]
    notes = []
    for rule in _SET_ASIDE:
        if s["weights"][rule] > 0:
            notes.append(f"{rule} weight {s['weights'][rule]:g} set aside (breaks the symmetry)")
            s["weights"][rule] = 0.0
    if s["waypoints"]:
        notes.append(f"route of {len(s['waypoints'])} waypoint(s) set aside")
    if s["mechanism"] != "none" or s.get("safety", "off") != "off":
        notes.append("evasion mechanism and safety filter set aside (no threat)")
    if len(sc.swarms) > 1 or sc.intruders:
        notes.append(f"analysing swarm {s['name']!r} alone")
    s.update(waypoints=[], mechanism="none", safety="off", heading_spread_deg=0.0)
    if count is not None:
        s["count"] = int(count)
    raw["swarms"] = [s]
    raw["intruders"] = []
    if "controller" in raw:
        raw["controller"] = "rules"
    if max_neighbors is not None:
        raw["simulation"]["max_neighbors"] = int(max_neighbors)
    one = parse_scenario(raw, sc.name)
    state, params = build(one)
    if state.n < 2:
        raise ScenarioError("count", state.n, "a swarm of at least 2 members")
    if all(params.weight(r)[0] == 0 for r in ANALYSED_RULES):
        raise ScenarioError(
            "weights", {r: 0 for r in ANALYSED_RULES}, "a positive weight for one of them"
        )
    return StabilityCase(one, state.evolve(waypoint=np.full(state.n, -1)), params, tuple(notes))


def case(
    n: int = 2,
    speed: float = 20.0,
    k_psi: float = 1.0,
    k_gamma: float = 1.0,
    weights: dict | None = None,
    min_interval: float = 60.0,
    detection: float = 500.0,
    planar: bool = True,
    min_turn_radius: float = 30.0,
    max_neighbors: int | None = None,
    dt: float = 0.05,
    seed: int = 0,
    uav: dict | None = None,
) -> StabilityCase:
    """A case from parameters (weights default to cohesion 1, the other rules 0).

    ``uav`` holds further keys of the scenario's ``uav`` table (e.g. ``max_roll_deg``).

    ``max_neighbors`` defaults to ``n - 1`` (every member senses every other). The other
    distances of the scenario are placed between ``min_interval`` and ``detection``.
    """
    w = {"cohesion": 1.0, "following": 0.0, "homing": 0.0, "dispersion": 0.0, "alliance": 0.0}
    w.update(weights or {})
    rc = min(5.0, 0.5 * min_interval)
    span = detection - min_interval
    raw = {
        "name": "stability",
        "simulation": {
            "dt": dt, "seed": seed, "planar": planar, "duration": max(1.0, dt),
            "record_interval": dt, "max_neighbors": max(1, max_neighbors or n - 1),
        },
        "swarms": [{
            "count": n, "spread": 10.0 * rc * (n + 1),
            "uav": {"speed": speed, "k_psi": k_psi, "k_gamma": k_gamma,
                    "min_turn_radius": min_turn_radius, **(uav or {})},
            "distances": {
                "detection": detection, "extended": min_interval + 0.75 * span,
                "evasion": min_interval + 0.5 * span, "min_interval": min_interval,
                "expanded_interval": min_interval + 0.25 * span, "collision_radius": rc,
            },
            "weights": {**w, "evasion": 0.0},
        }],
    }  # fmt: skip
    return case_from_scenario(parse_scenario(raw, "stability"))


def vector_field(c: StabilityCase, x: np.ndarray) -> np.ndarray:
    """The closed-loop rates dx/dt the simulator integrates, at state ``x`` ``[dim]``.

    Position rates are eqs (1)–(3), ``V u(psi, gamma)`` (kinematics.unit_velocity). The angular
    rates are the ones :func:`swarmguard.simulate.step` applies: its sense -> rules -> blend (8)–(9)
    -> saturated proportional control (6)–(7) stages, read off one step as
    ``wrap(psi+ - psi) / dt`` and ``(gamma+ - gamma) / dt`` (exact: the step adds rate * dt).
    """
    s = c.unpack(x)
    new = step(s, c.params)
    dt = c.params.dt
    rp = wrap_angle(new.psi - s.psi) / dt
    u = unit_velocity(s.psi, s.gamma) * s.speed[:, None]
    if c.planar:
        return np.concatenate([u[:, 0], u[:, 1], rp])
    rg = (new.gamma - s.gamma) / dt
    return np.concatenate([u.T.ravel(), rp, rg])


def _positions(c: StabilityCase, x: np.ndarray) -> np.ndarray:
    n = c.n
    return x[: (2 if c.planar else 3) * n].reshape(-1, n).T


def _size(c: StabilityCase, x: np.ndarray) -> float:
    """The swarm scale [m] at ``x`` (``metrics.swarm_scale`` of the one swarm)."""
    p = _positions(c, x)
    return float(swarm_scale(p, np.zeros(c.n, np.int64), 1)[0])


def comoving_field(c: StabilityCase, x: np.ndarray, omega: float) -> np.ndarray:
    """The rates seen from a frame that moves with the swarm's centroid and turns at ``omega``.

    ``g = f(x) - [v_mean + omega z × (p - c)] - [omega for psi]``: zero at a relative
    equilibrium (the whole swarm translating and turning rigidly at ``omega`` [rad/s]).
    """
    f = vector_field(c, x)
    n = c.n
    p = _positions(c, x)
    dp = p - p.mean(axis=0)
    k = p.shape[1]
    g = f.copy()
    vel = f[: k * n].reshape(k, n).T
    vel = vel - vel.mean(axis=0)
    vel[:, 0] += omega * dp[:, 1]
    vel[:, 1] -= omega * dp[:, 0]
    g[: k * n] = vel.T.ravel()
    g[k * n : (k + 1) * n] -= omega
    return g
