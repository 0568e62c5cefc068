"""MVP, the modified voltage potential (Hoekstra, van Gent, Ruigrok, "Designing for safety: the
free flight air traffic management concept", Reliability Engineering & System Safety 75, 2002;
Hoekstra & Ellerbroek, "BlueSky ATC simulator project", ICRAT 2016, whose ``MVP`` resolver is the
reference implementation), heading-only.

Detection (state-based, ``conflicts.detect``): UAV i and a sensed neighbour j are in conflict
when, flying straight on at their current velocities, they would come closer than R = the
protected-zone radius (``separation``) within the look-ahead time.

Resolution: for each of its conflicts, UAV i moves its velocity away from j's predicted position
at the closest point of approach. With d = p_j − p_i, u = v_j − v_i, tcpa = −d·u / |u|² and the
miss vector d_cpa = d + u tcpa, the displacement is

    Δv_ij = (R' / e − |d_cpa|) d_cpa / (|d_cpa| |tcpa|),    R' = f R (f = ``mvp_margin``),
    e = cos(asin(R' / |d|) − asin(|d_cpa| / |d|))   (when R' < |d| and |d_cpa| < |d|, else 1),

the distance the miss vector lacks to R' spread over the time left (e is Ellerbroek's correction
in BlueSky: the displaced path must be tangent to the zone, not just reach R' at tcpa). UAV i flies
v_i − Σ_j Δv_ij, summed over its conflicts. A miss vector of (almost) zero, an exact head-on, is
given the direction perpendicular to d, to the right of i's line of sight to j, as in BlueSky:
both UAVs of an exact head-on then turn left.
Every UAV of a pair resolves in full (BlueSky's cooperative default): together they open the miss
distance twice over. Non-cooperative intruders do not resolve; the UAV's own displacement is then
what resolves the conflict.

Heading only (speed is constant): the new velocity's heading is flown through the rules' heading
loop (``heading.heading_rate``); a UAV without a conflict flies the rules' nominal command. |tcpa|
is bounded below by dt so that a pair at its closest point still gets a finite displacement.
"""

from __future__ import annotations

import numpy as np

from ..conflicts import detect
from ..params import FlightParams
from ..state import SwarmState
from .heading import PeerController, heading_rate

__all__ = ["MVPController", "mvp_displacement"]


def mvp_displacement(
    dp: np.ndarray, dv: np.ndarray, tcpa: np.ndarray, radius: float, dt_min: float = 1e-3
) -> np.ndarray:
    """MVP's velocity displacement ``[K, 2]`` [m/s] of UAV i away from j (see the module) for
    pairs with d = p_j − p_i ``dp`` ``[K, 2]`` [m], u = v_j − v_i ``dv`` ``[K, 2]`` [m/s], their
    ``tcpa`` ``[K]`` [s] and the protected radius R' ``radius`` [m] (margin included). UAV i
    flies v_i − Δv."""
    dcpa = dp + dv * tcpa[:, None]
    dist = np.linalg.norm(dp, axis=1)
    miss = np.linalg.norm(dcpa, axis=1)
    tiny = miss <= 1e-3
    # an exact head-on: the miss vector is taken perpendicular to the line of sight
    perp = np.stack([dp[:, 1], -dp[:, 0]], axis=1) / np.maximum(dist, 1e-12)[:, None] * 1e-3
    dcpa = np.where(tiny[:, None], perp, dcpa)
    miss = np.where(tiny, 1e-3, miss)
    with np.errstate(invalid="ignore"):
        corr = (radius < dist) & (miss < dist)
        e = np.where(
            corr,
            np.cos(
                np.arcsin(np.clip(radius / dist, -1, 1)) - np.arcsin(np.clip(miss / dist, -1, 1))
            ),
            1.0,
        )
    gap = np.where(corr, radius / e, radius) - miss
    t = np.maximum(np.abs(tcpa), dt_min)
    return gap[:, None] * dcpa / (miss * t)[:, None]


class MVPController(PeerController):
    """MVP conflict detection and heading-only resolution (see module)."""

    name = "mvp"

    def __init__(self, settings, params: FlightParams, state: SwarmState) -> None:
        super().__init__(settings, params, state)
        self.in_conflict = 0  # UAV-steps with at least one conflict
        self.pair_conflicts = 0  # (UAV, neighbour) conflicts resolved, summed over steps

    def _decide(self, state, params, nominal_heading, nominal_rate, i, j) -> np.ndarray:
        s = self.settings
        vel = state.speed[:, None] * np.stack([np.cos(state.psi), np.sin(state.psi)], axis=1)
        pos = state.pos[:, :2]
        dp, dv = pos[j] - pos[i], vel[j] - vel[i]
        conflict, tcpa, _ = detect(dp, dv, s.separation, s.lookahead)
        heading = nominal_heading.copy()
        if conflict.any():
            ci = i[conflict]
            disp = mvp_displacement(
                dp[conflict], dv[conflict], tcpa[conflict], s.mvp_margin * s.separation,
                float(params.dt),
            )  # fmt: skip
            total = np.zeros((state.n, 2))
            np.add.at(total, ci, disp)
            hit = np.zeros(state.n, bool)
            hit[ci] = True
            new = vel - total
            heading[hit] = np.arctan2(new[hit, 1], new[hit, 0])
            self.in_conflict += int(np.count_nonzero(hit & self.members))
            self.pair_conflicts += int(ci.size)
        rate = heading_rate(state.psi, heading, params.k_psi, params.psi_rate_max)
        # no conflict: exactly the rules' command
        return np.where(heading == nominal_heading, nominal_rate, rate)

    def extra(self) -> dict:
        return {"conflict_uav_steps": self.in_conflict, "pair_conflicts": self.pair_conflicts}
