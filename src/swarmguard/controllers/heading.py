"""What the peer methods (ORCA, MVP, CBF) share: a safety layer on the rules' command that flies
a constant-speed, turn-rate-limited UAV.

The rules compute their blended heading deviation Δψ (seed eqs 8–9) as usual; a peer controller
reads it as the *nominal* command, changes it where its method sees a conflict, and returns the
turn rate. A peer that resolves in velocity (ORCA, MVP) returns a new heading ψ*, which is flown
through the same heading loop as the rules (seed eq. 6), ψ' = sat(k_ψ wrap(ψ* − ψ), r_max); a
peer that resolves in turn rate (the CBF filter) returns the rate itself. Speed stays constant.

The neighbours each UAV resolves against are its sensed picture, the same as the rules': the k
nearest mates and the k nearest threats within the detection distance (``neighbors.knn``).
Scripted intruders are never flown by a controller (NaN: their script).
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod

import numpy as np

from ..kinematics import wrap_angle
from ..neighbors import Neighbors
from ..params import FlightParams
from ..state import SwarmState

__all__ = ["PeerController", "heading_rate", "sensed_pairs"]


def heading_rate(
    psi: np.ndarray, heading: np.ndarray, k_psi: np.ndarray, rate_max: np.ndarray
) -> np.ndarray:
    """Turn rate ``[N]`` [rad/s] that flies heading ``psi`` toward ``heading`` (both ``[N]``
    rad): seed eq. (6), sat(k_ψ wrap(heading − ψ), r_max)."""
    return np.clip(k_psi * wrap_angle(heading - psi), -rate_max, rate_max)


def sensed_pairs(mates: Neighbors, threats: Neighbors) -> tuple[np.ndarray, np.ndarray]:
    """``(i, j)`` ``[K]`` of every sensed (UAV, neighbour) pair, mates and threats, once per
    direction (UAV i senses j)."""
    rows, cols = [], []
    for pic in (mates, threats):
        if pic.idx.shape[0] == 0:
            continue
        ok = pic.idx >= 0
        rows.append(np.broadcast_to(np.arange(pic.idx.shape[0])[:, None], ok.shape)[ok])
        cols.append(pic.idx[ok])
    if not rows:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(rows).astype(np.int64), np.concatenate(cols).astype(np.int64)


class PeerController(ABC):
    """Shared machinery of the peer methods: called every simulator step with the rules' nominal
    deviation, times every decision, counts what each method reports.

    Attributes:
        cycle_times: wall time [s] of each decision (the whole swarm's), one per step; the rules'
            own decision (the nominal) is timed by ``simulate.step``'s clock and is not in it.
        conflicts: UAV-steps whose command the method changed (it saw a conflict).
    """

    name = "peer"
    #: ``simulate.step`` passes the rules' deviation Δψ ``[N]`` as ``nominal``
    uses_rules = True

    def __init__(self, settings, params: FlightParams, state: SwarmState) -> None:
        if not params.planar:
            raise ValueError(f"the {self.name} controller is planar: set simulation.planar = true")
        self.settings = settings
        self.members = ~np.asarray(params.scripted, bool)
        self.cycle_times: list[float] = []
        self.changed = 0
        self.steps = 0

    @abstractmethod
    def _decide(self, state, params, nominal_heading, nominal_rate, i, j) -> np.ndarray:
        """The method's turn rates ``[N]`` [rad/s] from the nominal heading and rate (``[N]``)
        and the sensed pairs ``(i, j)``."""

    def command(
        self,
        state: SwarmState,
        params: FlightParams,
        target: np.ndarray,
        mates: Neighbors,
        threats: Neighbors,
        nominal: np.ndarray | None = None,
    ) -> np.ndarray:
        """Turn-rate override ``[N]`` [rad/s] (NaN for scripted intruders).

        Args:
            state, params: the swarm now.
            target: ``[N, 3]`` route targets [m] (unused: the rules' command already homes).
            mates, threats: the sensed neighbours.
            nominal: the rules' blended heading deviation Δψ ``[N]`` [rad] (None: fly straight).
        """
        t0 = time.perf_counter()
        dpsi = np.zeros(state.n) if nominal is None else np.asarray(nominal, float)
        heading = state.psi + dpsi
        rate = np.clip(params.k_psi * dpsi, -params.psi_rate_max, params.psi_rate_max)
        i, j = sensed_pairs(mates, threats)
        keep = self.members[i]
        out = self._decide(state, params, heading, rate, i[keep], j[keep])
        out = np.where(self.members, out, np.nan)
        self.changed += int(np.count_nonzero(self.members & (np.abs(out - rate) > 1e-9)))
        self.steps += 1
        self.cycle_times.append(time.perf_counter() - t0)
        return out

    def extra(self) -> dict:
        """Method-specific statistics for :meth:`summary`."""
        return {}

    def summary(self) -> dict:
        """JSON-ready statistics of the run so far."""
        ct = np.asarray(self.cycle_times) * 1e3
        return {
            "controller": self.name,
            "cycles": len(self.cycle_times),
            "changed_uav_steps": self.changed,
            "cycle_time_median_ms": float(np.median(ct)) if ct.size else math.nan,
            "cycle_time_max_ms": float(ct.max()) if ct.size else math.nan,
            # the keys the CLI's run summary prints for every controller
            "solves": len(self.cycle_times),
            "solver_failures": 0,
            **self.extra(),
        }
