"""ORCA, optimal reciprocal collision avoidance (van den Berg, Guy, Lin, Manocha, "Reciprocal
n-body collision avoidance", ISRR 2009 / STAR 70, 2011), through RVO2 (the authors' C++ library)
by its Python binding ``pyrvo``.

Every step, each UAV is an RVO2 agent at its position with its current velocity V (cos ψ, sin ψ),
its preferred velocity the rules' nominal V (cos ψ*, sin ψ*) (ψ* = ψ + Δψ, the rules' desired
heading), radius ``separation / 2`` (two agents keep ``separation`` apart), maximum speed V, time
horizon ``lookahead``, and RVO2's own neighbour search within the UAV's detection distance (its k
nearest, k = ``max_neighbors``). RVO2 solves each agent's ORCA linear program (the half-planes of
its neighbours, inside the speed disk) and returns its new velocity v*.

A UAV cannot fly v*: its speed is constant and its turn rate bounded. The heading of v* becomes a
heading command flown through the rules' heading loop (``heading.heading_rate``), and its length
is dropped. That is what it costs ORCA's guarantee: ORCA proves collision-free motion for agents
that take v* at once (holonomic, any speed up to V). Here the velocity is reached only after a
turn of up to (|ψ* − ψ|) / r_max seconds, and at full speed V where ORCA may have asked for less:
the reciprocal half-planes of the next step are built from velocities the other agent did not
fly. ``slowed`` counts the UAV-steps where ORCA asked for less than 90 % of V (the speed part it
did not get). Scripted intruders are agents too (ORCA has no non-cooperative agent) that keep
flying their script: they do not take their half of the avoidance, and ORCA does not know it.
"""

from __future__ import annotations

import numpy as np

from ..params import FlightParams
from ..state import SwarmState
from .heading import PeerController, heading_rate

__all__ = ["ORCAController"]

#: below this fraction of V, ORCA's new velocity has no reliable heading: the UAV holds its own
_STILL = 1e-3


class ORCAController(PeerController):
    """ORCA through RVO2 (``pyrvo``) as a heading command (see module)."""

    name = "orca"

    def __init__(self, settings, params: FlightParams, state: SwarmState) -> None:
        super().__init__(settings, params, state)
        import pyrvo  # the binding is imported when ORCA is asked for

        s = settings
        self.radius = 0.5 * float(s.separation)
        n = state.n
        # RVOSimulator(timeStep, neighborDist, maxNeighbors, timeHorizon, timeHorizonObst,
        # radius, maxSpeed): the defaults of every agent, set per agent below
        self.sim = pyrvo.RVOSimulator(
            float(params.dt), float(np.max(params.detection, initial=1.0)),
            int(params.max_neighbors), float(s.lookahead), float(s.lookahead), self.radius,
            float(np.max(state.speed, initial=1.0)),
        )  # fmt: skip
        for i in range(n):
            a = self.sim.add_agent((float(state.pos[i, 0]), float(state.pos[i, 1])))
            self.sim.set_agent_max_speed(a, float(state.speed[i]))
            self.sim.set_agent_neighbor_dist(a, float(params.detection[i]))
        self.slowed = 0
        self.speed_fraction: list[float] = []

    def _decide(self, state, params, nominal_heading, nominal_rate, i, j) -> np.ndarray:
        n = state.n
        v = state.speed
        c, s = np.cos(state.psi), np.sin(state.psi)
        pc, ps = np.cos(nominal_heading), np.sin(nominal_heading)
        sim = self.sim
        for k in range(n):
            sim.set_agent_position(k, (float(state.pos[k, 0]), float(state.pos[k, 1])))
            sim.set_agent_velocity(k, (float(v[k] * c[k]), float(v[k] * s[k])))
            sim.set_agent_pref_velocity(k, (float(v[k] * pc[k]), float(v[k] * ps[k])))
        sim.do_step()  # the ORCA programs of every agent (it also moves them: reset next step)
        new = np.array([sim.get_agent_velocity(k).to_tuple() for k in range(n)], float)
        norm = np.hypot(new[:, 0], new[:, 1])
        frac = norm / v
        heading = np.where(frac > _STILL, np.arctan2(new[:, 1], new[:, 0]), state.psi)
        m = self.members
        self.slowed += int(np.count_nonzero(m & (frac < 0.9)))
        if m.any():
            self.speed_fraction.append(float(frac[m].mean()))
        return heading_rate(state.psi, heading, params.k_psi, params.psi_rate_max)

    def extra(self) -> dict:
        f = np.asarray(self.speed_fraction)
        return {
            "slowed_uav_steps": self.slowed,
            "mean_speed_fraction": float(f.mean()) if f.size else None,
            "radius_m": self.radius,
        }
