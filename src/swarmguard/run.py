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
        frames_safety: ``[F, N]`` int8 the decision layer's class of each UAV at each frame (0 free,
            1 conflict, 2 emergency; 0 at the first frame), ``[0, N]`` when no swarm filters.
        swarm: ``[N]`` group ids (swarms, then one group per intruder); n_swarms: number of
            groups, intruders included (the per-group series below have this many columns).
        member: ``[N]`` bool, a swarm member (not a scripted intruder); None: every UAV is one.
        n_member_swarms: number of swarms proper (groups ``>= n_member_swarms`` are intruders);
            None: ``n_swarms``. The summary's manoeuvre measures are over members, per swarm.
        t: ``[T]`` metric sample times [s].
        min_within: ``[T, S]``; min_across ``[T]``; collisions ``[T]``; scale ``[T, S]`` (see metrics).
        alert: ``[T, S]`` bool, the swarm flew an evasion mode at that sample.
        expanded: ``[T, S]`` bool, the swarm's minimum interval was expanded (member mechanism).
        safety_counts: ``[T', 3]`` UAVs classed free / conflict / emergency by the decision layer at
            each metric sample (empty when no swarm filters).
        off_table: ``[T']`` sensed pairs the decision layer classed free only because they lay off
            its tables' box, at each metric sample (empty when no swarm filters).
        knn_truncated: ``[T]`` UAVs that sensed only ``max_neighbors`` of more members within the
            detection distance in the step before the sample; threats_truncated ``[T]`` the same
            for the threat picture (other swarms and intruders).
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
        route_planned: ``[N]`` planned route length [m] (``conflicts.route_lengths``; NaN: no
            route); route_done_path, route_done_t ``[N]`` the path flown [m] and the time [s]
            when the UAV's route was completed (NaN: not completed).
        conflicts: the run's ``conflicts.ConflictLog`` when :func:`simulate` was asked for the
            conflict measures, else None.
    """

    swarm: np.ndarray
    n_swarms: int
    member: np.ndarray | None = None
    n_member_swarms: int | None = None
    frames_t: list = field(default_factory=list)
    frames_pos: list = field(default_factory=list)
    frames_psi: list = field(default_factory=list)
    frames_gamma: list = field(default_factory=list)
    frames_safety: list = field(default_factory=list)
    t: list = field(default_factory=list)
    min_within: list = field(default_factory=list)
    min_across: list = field(default_factory=list)
    collisions: list = field(default_factory=list)
    scale: list = field(default_factory=list)
    alert: list = field(default_factory=list)
    safety_counts: list = field(default_factory=list)
    expanded: list = field(default_factory=list)
    off_table: list = field(default_factory=list)
    knn_truncated: list = field(default_factory=list)
    threats_truncated: list = field(default_factory=list)
    heading_change: np.ndarray | None = None
    peak_turn_rate: np.ndarray | None = None
    track_cost: np.ndarray | None = None
    path_change: np.ndarray | None = None
    path_length: np.ndarray | None = None
    final: SwarmState | None = None
    controller: dict | None = None
    step_time: np.ndarray | None = None
    decision_time: np.ndarray | None = None
    route_planned: np.ndarray | None = None
    route_done_path: np.ndarray | None = None
    route_done_t: np.ndarray | None = None
    conflicts: object = None

    def finish(self) -> Run:
        """Turn the recorded lists into arrays (called once by :func:`simulate`)."""
        self.frames_t = np.asarray(self.frames_t, dtype=float)
        self.frames_pos = np.asarray(self.frames_pos, dtype=float).reshape(-1, self.swarm.size, 3)
        self.frames_psi = np.asarray(self.frames_psi, dtype=float).reshape(-1, self.swarm.size)
        self.frames_gamma = np.asarray(self.frames_gamma, dtype=float).reshape(-1, self.swarm.size)
        self.frames_safety = np.asarray(self.frames_safety, dtype=np.int8).reshape(
            -1, self.swarm.size
        )
        self.t = np.asarray(self.t, dtype=float)
        self.min_within = np.asarray(self.min_within, dtype=float).reshape(-1, self.n_swarms)
        self.min_across = np.asarray(self.min_across, dtype=float)
        self.collisions = np.asarray(self.collisions, dtype=np.int64)
        self.scale = np.asarray(self.scale, dtype=float).reshape(-1, self.n_swarms)
        self.alert = np.asarray(self.alert, dtype=bool).reshape(-1, self.n_swarms)
        self.expanded = np.asarray(self.expanded, dtype=bool).reshape(-1, self.n_swarms)
        self.safety_counts = np.asarray(self.safety_counts, dtype=np.int64).reshape(-1, 3)
        self.off_table = np.asarray(self.off_table, dtype=np.int64)
        self.knn_truncated = np.asarray(self.knn_truncated, dtype=np.int64)
        self.threats_truncated = np.asarray(self.threats_truncated, dtype=np.int64)
        if self.member is None:
            self.member = np.ones(self.swarm.size, dtype=bool)
        if self.n_member_swarms is None:
            self.n_member_swarms = self.n_swarms
        return self

    def frame_values(self) -> dict[str, np.ndarray]:
        """The recorded per-frame arrays ``[F, N]`` by name: x, y, z, psi, gamma (and safety when
        the decision layer ran)."""
        out = {
            "x": self.frames_pos[:, :, 0],
            "y": self.frames_pos[:, :, 1],
            "z": self.frames_pos[:, :, 2],
            "psi": self.frames_psi,
            "gamma": self.frames_gamma,
        }
        safety = np.asarray(self.frames_safety)
        if safety.shape == self.frames_psi.shape and safety.size:
            out["safety"] = safety
        return out

    def to_xarray(self, names: list[str] | None = None):
        """The recorded frames as an xarray Dataset, dimensions ``time`` x ``uav`` (variables x,
        y, z [m], psi, gamma [rad], safety; coordinate ``swarm`` per UAV, and ``swarm_name`` from
        ``names``, one per group), with the run's summary as JSON text in ``attrs``."""
        import json

        from .data import dataset_from_frames

        label = None if names is None else [names[s] for s in self.swarm]
        attrs = {"summary": json.dumps(_plain(self.summary()))}
        return dataset_from_frames(self.frames_t, self.frame_values(), self.swarm, label, attrs)

    def to_dataframe(self, names: list[str] | None = None):
        """The recorded frames as a pandas DataFrame, one row per UAV per frame (the layout of
        ``trajectories.parquet`` and :func:`swarmguard.load_run`)."""
        ds = self.to_xarray(names)
        df = ds.to_dataframe().reset_index()
        df.insert(0, "t", df.pop("time"))
        return df

    @property
    def duration(self) -> float:
        return float(self.final.t) if self.final is not None else 0.0

    def per_swarm(self, values: np.ndarray, reduce=np.mean) -> list[float | None]:
        """``reduce`` of a per-UAV array over the members of each swarm (intruders left out),
        indexed by swarm; None for a swarm without members."""
        out = []
        for s in range(self.n_member_swarms):
            v = values[self.member & (self.swarm == s)]
            out.append(float(reduce(v)) if v.size else None)
        return out

    def summary(self) -> dict:
        """Run-level numbers (JSON-ready): worst separations, collisions, scale, manoeuvre cost.

        Separations, collisions and scales are per group (intruders included: their min distance
        to the swarms is in ``min_separation_across_m``). The manoeuvre measures (heading change,
        turn rate, track cost, path angle change, path length) are over swarm members only:
        ``mean_*`` over all members, ``*_per_swarm`` lists over each swarm's members, indexed by
        swarm. A scripted intruder's track cost, measured against heading 0, would mean nothing.
        ``knn_truncated_max`` is the most UAVs whose mate picture was cut at ``max_neighbors`` in
        any metric sample and ``knn_truncated_samples`` the samples with any such UAV (likewise
        ``threats_truncated_*``); ``off_table_pair_samples`` sums, over metric samples, the
        sensed pairs the decision layer called free only because they lay off its tables.
        """
        extra = {} if self.controller is None else {"controller": self.controller}
        if self.conflicts is not None:
            extra["conflicts"] = self.conflicts.summary()
        if self.route_planned is not None:
            extra["route"] = self.route_summary()
        mw = self.min_within.min(axis=0) if self.min_within.size else np.full(self.n_swarms, np.inf)
        m = self.member
        ns = int(self.n_member_swarms)
        duration = max(self.duration, 1e-12)

        def mean(a: np.ndarray) -> float | None:
            return float(np.mean(a[m])) if m.any() else None

        return {
            "duration_s": round(float(self.final.t), 9) if self.final is not None else 0.0,
            "n_uav": int(self.swarm.size),
            "n_swarms": int(self.n_swarms),
            # per swarm: the member swarms only (an intruder is a one-UAV group after them)
            "min_separation_within_m": [_finite(v) for v in mw[:ns]],
            "min_separation_across_m": _finite(self.min_across.min())
            if self.min_across.size
            else None,
            "collision_pair_samples": int(self.collisions.sum()),
            "max_collision_pairs": int(self.collisions.max()) if self.collisions.size else 0,
            "final_scale_m": [float(v) for v in self.scale[-1, :ns]] if self.scale.size else [],
            "max_scale_m": (
                [float(v) for v in self.scale.max(axis=0)[:ns]] if self.scale.size else []
            ),
            "n_members": int(m.sum()),
            "n_member_swarms": int(self.n_member_swarms),
            "mean_heading_change_rad": mean(self.heading_change),
            "mean_turn_rate_rad_s": _div(mean(self.heading_change), duration),
            "peak_turn_rate_rad_s": float(np.max(self.peak_turn_rate[m], initial=0.0)),
            "mean_track_cost_rad_s": mean(self.track_cost),
            "mean_path_angle_change_rad": mean(self.path_change),
            "mean_path_length_m": mean(self.path_length),
            "mean_heading_change_rad_per_swarm": self.per_swarm(self.heading_change),
            "mean_turn_rate_rad_s_per_swarm": [
                _div(v, duration) for v in self.per_swarm(self.heading_change)
            ],
            "peak_turn_rate_rad_s_per_swarm": self.per_swarm(self.peak_turn_rate, np.max),
            "mean_track_cost_rad_s_per_swarm": self.per_swarm(self.track_cost),
            "mean_path_angle_change_rad_per_swarm": self.per_swarm(self.path_change),
            "mean_path_length_m_per_swarm": self.per_swarm(self.path_length),
            "metric_samples": int(self.t.size),
            "knn_truncated_max": int(self.knn_truncated.max(initial=0)),
            "knn_truncated_samples": int(np.count_nonzero(self.knn_truncated)),
            "threats_truncated_max": int(self.threats_truncated.max(initial=0)),
            "threats_truncated_samples": int(np.count_nonzero(self.threats_truncated)),
            "off_table_pair_samples": int(self.off_table.sum()) if self.off_table.size else 0,
            **extra,
        }

    def route_summary(self) -> dict:
        """The members' route efficiency: the share that completed their route, and, over those,
        the extra path length flown against the planned route (mean [m] and relative [%]) and the
        mean completion time [s]."""
        m = self.member & np.isfinite(self.route_planned)
        done = m & np.isfinite(self.route_done_path)
        extra = self.route_done_path[done] - self.route_planned[done]
        rel = extra / np.maximum(self.route_planned[done], 1e-9)
        return {
            "members_with_route": int(m.sum()),
            "completed": float(done.sum() / m.sum()) if m.any() else None,
            "mean_extra_path_m": float(extra.mean()) if done.any() else None,
            "mean_extra_path_pct": float(100.0 * rel.mean()) if done.any() else None,
            "max_extra_path_pct": float(100.0 * rel.max()) if done.any() else None,
            "mean_completion_time_s": float(self.route_done_t[done].mean()) if done.any() else None,
        }


def _div(v: float | None, d: float) -> float | None:
    return None if v is None else v / d


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _plain(v):
    """JSON-ready values (NaN and inf -> None; NumPy -> Python)."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v
