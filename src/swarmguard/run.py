"""What one simulation produced: :class:`Run`, the recorded frames and metric series, and its
summaries (per swarm, over members only)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .state import SwarmState

__all__ = ["Run"]


@dataclass(eq=False)
class Run:
    """What one simulation produced.

    Attributes:
        frames_t: ``[F]`` recorded times [s]; frames_pos ``[F, N, 3]``; frames_psi, frames_gamma ``[F, N]``.
        swarm: ``[N]`` swarm ids; n_swarms: number of swarms.
        t: ``[T]`` metric sample times [s].
        min_within: ``[T, S]``; min_across ``[T]``; collisions ``[T]``; scale ``[T, S]`` (see metrics).
        alert: ``[T, S]`` bool, the swarm flew an evasion mode at that sample.
        expanded: ``[T, S]`` bool, the swarm's minimum interval was expanded (member mechanism).
        safety_counts: ``[T', 3]`` UAVs classed free / conflict / emergency by the decision layer at
            each metric sample (empty when no swarm filters).
        heading_change: ``[N]`` integrated |psi'| dt per UAV [rad]; path_change: same for gamma.
        peak_turn_rate: ``[N]`` largest |psi'| [rad/s].
        track_cost: ``[N]`` integrated |wrap(psi - psi_track)| dt [rad s], psi_track the heading of
            the UAV's current route leg (0 for UAVs without a route).
        path_length: ``[N]`` distance flown [m].
        final: the last state.
        controller: the controller's statistics (``MPCController.summary``), None for the rules.
        step_time: ``[K]`` wall time of each step [s] when :func:`simulate` was asked to time them;
            decision_time ``[K]`` the part of each step that decides the commands (see
            :func:`step`'s ``clock``).
    """

    swarm: np.ndarray
    n_swarms: int
    frames_t: list = field(default_factory=list)
    frames_pos: list = field(default_factory=list)
    frames_psi: list = field(default_factory=list)
    frames_gamma: list = field(default_factory=list)
    t: list = field(default_factory=list)
    min_within: list = field(default_factory=list)
    min_across: list = field(default_factory=list)
    collisions: list = field(default_factory=list)
    scale: list = field(default_factory=list)
    alert: list = field(default_factory=list)
    safety_counts: list = field(default_factory=list)
    expanded: list = field(default_factory=list)
    heading_change: np.ndarray | None = None
    peak_turn_rate: np.ndarray | None = None
    track_cost: np.ndarray | None = None
    path_change: np.ndarray | None = None
    path_length: np.ndarray | None = None
    final: SwarmState | None = None
    controller: dict | None = None
    step_time: np.ndarray | None = None
    decision_time: np.ndarray | None = None

    def finish(self) -> Run:
        """Turn the recorded lists into arrays (called once by :func:`simulate`)."""
        self.frames_t = np.asarray(self.frames_t, dtype=float)
        self.frames_pos = np.asarray(self.frames_pos, dtype=float).reshape(-1, self.swarm.size, 3)
        self.frames_psi = np.asarray(self.frames_psi, dtype=float).reshape(-1, self.swarm.size)
        self.frames_gamma = np.asarray(self.frames_gamma, dtype=float).reshape(-1, self.swarm.size)
        self.t = np.asarray(self.t, dtype=float)
        self.min_within = np.asarray(self.min_within, dtype=float).reshape(-1, self.n_swarms)
        self.min_across = np.asarray(self.min_across, dtype=float)
        self.collisions = np.asarray(self.collisions, dtype=np.int64)
        self.scale = np.asarray(self.scale, dtype=float).reshape(-1, self.n_swarms)
        self.alert = np.asarray(self.alert, dtype=bool).reshape(-1, self.n_swarms)
        self.expanded = np.asarray(self.expanded, dtype=bool).reshape(-1, self.n_swarms)
        self.safety_counts = np.asarray(self.safety_counts, dtype=np.int64).reshape(-1, 3)
        return self

    @property
    def duration(self) -> float:
        return float(self.final.t) if self.final is not None else 0.0

    def summary(self) -> dict:
        """Run-level numbers (JSON-ready): worst separations, collisions, scale, manoeuvre cost."""
        extra = {} if self.controller is None else {"controller": self.controller}
        mw = self.min_within.min(axis=0) if self.min_within.size else np.full(self.n_swarms, np.inf)
        return {
            "duration_s": round(float(self.final.t), 9) if self.final is not None else 0.0,
            "n_uav": int(self.swarm.size),
            "n_swarms": int(self.n_swarms),
            "min_separation_within_m": [_finite(v) for v in mw],
            "min_separation_across_m": _finite(self.min_across.min())
            if self.min_across.size
            else None,
            "collision_pair_samples": int(self.collisions.sum()),
            "max_collision_pairs": int(self.collisions.max()) if self.collisions.size else 0,
            "final_scale_m": [float(v) for v in self.scale[-1]] if self.scale.size else [],
            "max_scale_m": [float(v) for v in self.scale.max(axis=0)] if self.scale.size else [],
            "mean_heading_change_rad": float(np.mean(self.heading_change)),
            "mean_turn_rate_rad_s": float(np.mean(self.heading_change)) / max(self.duration, 1e-12),
            "peak_turn_rate_rad_s": float(np.max(self.peak_turn_rate, initial=0.0)),
            "mean_track_cost_rad_s": float(np.mean(self.track_cost)),
            "mean_path_angle_change_rad": float(np.mean(self.path_change)),
            "mean_path_length_m": float(np.mean(self.path_length)),
            **extra,
        }


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None
