"""The standard conflict measures of air traffic management, per pair and per run.

A *conflict* is a predicted loss of separation: flying straight on at their current velocities,
two UAVs would come closer than the separation minimum S within the look-ahead time (state-based
conflict detection, as in BlueSky's ``StateBased`` detector and Hoekstra 2002). A *loss of
separation* (LoS) is an actual distance below S; a *near mid-air collision* (NMAC) an actual
distance below the NMAC threshold. docs/model.md ("Conflict measures") states the thresholds and
their sources.

:func:`cpa` and :func:`detect` are the pair geometry (also used by the MVP resolver,
``controllers/mvp.py``). :class:`ConflictLog` accumulates the measures over a run from samples of
the state: for every pair, the LoS events (entries into LoS), their duration and their depth (the
deepest intrusion S − d), the NMAC events, the conflict events (entries into conflict), and, for
pairs of different groups that came within ``encounter_radius``, the closest point of approach
(dCPA, the smallest distance flown, and tCPA, when). A pair is counted when at least one of its
UAVs is ``counted`` (a swarm member), so two intruders meeting are not the swarms' conflict.

All distances in m, times in s; positions ``[N, 3]``, velocities ``[N, 3]`` m/s. Distances are
3-D (in planar runs, horizontal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["ConflictLog", "ConflictSettings", "cpa", "detect", "route_lengths"]


@dataclass(frozen=True)
class ConflictSettings:
    """Thresholds of the measures.

    Attributes:
        separation: S, the separation minimum [m]; closer is a loss of separation.
        nmac: the NMAC threshold [m] (for UAVs, see docs/model.md); closer is a near mid-air
            collision.
        lookahead: the conflict detector's look-ahead time [s].
        encounter_radius: pairs of different groups that come this close have their CPA reported
            [m].
    """

    separation: float = 20.0
    nmac: float = 10.0
    lookahead: float = 8.0
    encounter_radius: float = 150.0


def cpa(dp: np.ndarray, dv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Time and distance of the closest point of approach of pairs flying straight on.

    Args:
        dp: ``[K, D]`` relative positions p_j − p_i [m]; dv: ``[K, D]`` relative velocities
            v_j − v_i [m/s].

    Returns:
        ``(tcpa [K] s, dcpa [K] m)``: tcpa = −dp·dv / |dv|² (0 for |dv| = 0; negative when the
        pair is already opening) and the distance |dp + dv tcpa| at that time.
    """
    v2 = np.einsum("kd,kd->k", dv, dv)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(v2 > 1e-12, -np.einsum("kd,kd->k", dp, dv) / v2, 0.0)
    d = np.linalg.norm(dp + dv * t[:, None], axis=1)
    return t, d


def detect(
    dp: np.ndarray, dv: np.ndarray, separation: float | np.ndarray, lookahead: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State-based conflict detection: pairs whose straight-line paths lose separation within
    the look-ahead.

    A pair is in conflict when dcpa < S and its intrusion interval [t_in, t_out] (the times the
    straight paths are closer than S, t = tcpa ∓ sqrt(S² − dcpa²) / |dv|) overlaps [0, lookahead]:
    t_in < lookahead and t_out > 0. A pair already inside S is in conflict while it stays so.

    Returns ``(conflict [K] bool, tcpa [K] s, dcpa [K] m)``.
    """
    t, d = cpa(dp, dv)
    s = np.broadcast_to(np.asarray(separation, float), t.shape)
    speed = np.linalg.norm(dv, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        half = np.sqrt(np.maximum(s * s - d * d, 0.0)) / speed
    inside = np.linalg.norm(dp, axis=1) < s
    still = speed <= 1e-9
    t_in, t_out = t - half, t + half
    conflict = np.where(still, inside, (d < s) & (t_in < lookahead) & (t_out > 0.0))
    return conflict, t, d


def route_lengths(
    origin: np.ndarray, waypoints: np.ndarray, first: np.ndarray, last: np.ndarray,
    capture: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """The planned route length of each UAV ``[N]`` [m]: from its swarm's start ``origin`` ``[N,
    3]`` through ``waypoints[first..last]`` to the capture circle of the last (the length less
    ``capture``); NaN for a UAV without a route (``first < 0``)."""
    n = origin.shape[0]
    out = np.full(n, np.nan)
    for i in range(n):
        if first[i] < 0 or last[i] < first[i]:
            continue
        pts = np.vstack([origin[i][None, :], waypoints[first[i] : last[i] + 1]])
        legs = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        out[i] = max(float(legs.sum()) - float(capture[i]), 0.0)
    return out


#: the per-pair arrays of :class:`ConflictLog` and their initial values
_FIELDS = {
    "min_d": np.inf, "t_min": np.nan, "los_events": 0, "los_time": 0.0, "nmac_events": 0,
    "conflict_events": 0, "in_los": False, "in_nmac": False, "in_conflict": False,
    "cross": False, "first_t": np.nan,
}  # fmt: skip


class ConflictLog:
    """The conflict measures of one run, accumulated from samples of the state.

    Call :meth:`update` at every sample (``simulate`` does, at the metric interval); the LoS time
    of a sample is the interval since the previous one, so a LoS shorter than the interval may be
    missed or rounded up: sample every step for exact counts.

    Args:
        settings: the thresholds.
        group: ``[N]`` group ids (swarms, then one per intruder); CPA is reported for pairs of
            different groups.
        counted: ``[N]`` bool, pairs with at least one such UAV are counted (None: every UAV).
    """

    def __init__(
        self, settings: ConflictSettings, group: np.ndarray, counted: np.ndarray | None = None
    ) -> None:
        self.settings = settings
        self.group = np.asarray(group, dtype=np.int64)
        self.n = self.group.size
        self.counted = np.ones(self.n, bool) if counted is None else np.asarray(counted, bool)
        self.codes = np.zeros(0, np.int64)  # sorted pair codes i * N + j (i < j)
        self.arr = {k: np.zeros(0, dtype=type(v) if not isinstance(v, float) else float)
                    for k, v in _FIELDS.items()}  # fmt: skip
        self.samples = 0
        self.t_prev: float | None = None
        self.duration = 0.0

    def _index(self, codes: np.ndarray) -> np.ndarray:
        """Indices of the (sorted, unique) ``codes`` in the registry, adding the new ones."""
        new = np.setdiff1d(codes, self.codes, assume_unique=True)
        if new.size:
            merged = np.union1d(self.codes, new)
            where = np.searchsorted(merged, self.codes)
            for k, init in _FIELDS.items():
                a = np.full(merged.size, init, dtype=self.arr[k].dtype)
                a[where] = self.arr[k]
                self.arr[k] = a
            self.codes = merged
        return np.searchsorted(self.codes, codes)

    def update(self, t: float, pos: np.ndarray, vel: np.ndarray) -> None:
        """Add the sample at time ``t`` [s]: positions ``[N, 3]`` [m], velocities ``[N, 3]``
        [m/s]."""
        s = self.settings
        dt = 0.0 if self.t_prev is None else float(t) - self.t_prev
        self.t_prev = float(t)
        self.samples += 1
        self.duration += dt
        vmax = float(np.linalg.norm(vel, axis=1).max(initial=0.0))
        reach = max(s.encounter_radius, 2.0 * vmax * s.lookahead + s.separation)
        pairs = cKDTree(pos).query_pairs(reach, output_type="ndarray")
        a = self.arr
        if pairs.size == 0:
            self._close(np.zeros(0, np.int64))
            return
        i, j = pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64)
        keep = self.counted[i] | self.counted[j]
        i, j = np.minimum(i[keep], j[keep]), np.maximum(i[keep], j[keep])
        dp, dv = pos[j] - pos[i], vel[j] - vel[i]
        d = np.linalg.norm(dp, axis=1)
        cross = self.group[i] != self.group[j]
        conflict, _, _ = detect(dp, dv, s.separation, s.lookahead)
        tracked = (d < s.separation) | conflict | (cross & (d < s.encounter_radius))
        codes = i[tracked] * self.n + j[tracked]
        order = np.argsort(codes)
        codes, d_t, c_t, x_t = codes[order], d[tracked][order], conflict[tracked][order], \
            cross[tracked][order]  # fmt: skip
        k = self._index(codes)
        a["cross"][k] |= x_t
        fresh = np.isnan(a["first_t"][k])
        a["first_t"][k[fresh]] = t
        closer = d_t < a["min_d"][k]
        a["min_d"][k[closer]] = d_t[closer]
        a["t_min"][k[closer]] = t
        los, nmac = d_t < s.separation, d_t < s.nmac
        a["los_events"][k] += los & ~a["in_los"][k]
        a["nmac_events"][k] += nmac & ~a["in_nmac"][k]
        a["conflict_events"][k] += c_t & ~a["in_conflict"][k]
        a["los_time"][k] += np.where(los & a["in_los"][k], dt, 0.0)
        # the pairs not seen in this sample are out of LoS, NMAC and conflict
        self._close(k)
        a["in_los"][k], a["in_nmac"][k], a["in_conflict"][k] = los, nmac, c_t

    def _close(self, seen: np.ndarray) -> None:
        gone = np.ones(self.codes.size, bool)
        gone[seen] = False
        for key in ("in_los", "in_nmac", "in_conflict"):
            self.arr[key][gone] = False

    def pairs(self) -> list[dict]:
        """One row per pair that lost separation, was in conflict, or (different groups) came
        within ``encounter_radius``: its UAVs, dCPA [m] and tCPA [s] (the smallest distance seen
        and when), its LoS events, LoS time [s], depth [m] (S − dCPA when it lost separation),
        NMAC and conflict events."""
        a, s = self.arr, self.settings
        out = []
        for k, code in enumerate(self.codes):
            if not (a["cross"][k] or a["los_events"][k] or a["conflict_events"][k]):
                continue
            d = float(a["min_d"][k])
            out.append({
                "i": int(code // self.n), "j": int(code % self.n), "cross": bool(a["cross"][k]),
                "dcpa_m": d, "tcpa_s": float(a["t_min"][k]),
                "los_events": int(a["los_events"][k]), "los_time_s": float(a["los_time"][k]),
                "los_depth_m": max(s.separation - d, 0.0),
                "nmac_events": int(a["nmac_events"][k]),
                "conflict_events": int(a["conflict_events"][k]),
            })  # fmt: skip
        return out

    def summary(self) -> dict:
        """The run's measures (JSON-ready): LoS (events, pairs, time, deepest intrusion), NMAC,
        conflicts detected, and the CPA of the encountering pairs (different groups within
        ``encounter_radius``)."""
        a, s = self.arr, self.settings
        los = a["los_events"] > 0
        enc = a["cross"] & (a["min_d"] < s.encounter_radius)
        dmin = float(a["min_d"].min(initial=math.inf))
        return {
            "separation_m": s.separation,
            "nmac_m": s.nmac,
            "lookahead_s": s.lookahead,
            "encounter_radius_m": s.encounter_radius,
            "samples": self.samples,
            "los_events": int(a["los_events"].sum()),
            "los_pairs": int(los.sum()),
            "los_time_s": float(a["los_time"].sum()),
            "los_max_time_s": float(a["los_time"].max(initial=0.0)),
            "los_max_depth_m": float(max(s.separation - dmin, 0.0)) if los.any() else 0.0,
            "los_max_depth_frac": float(max(s.separation - dmin, 0.0) / s.separation)
            if los.any()
            else 0.0,
            "nmac_events": int(a["nmac_events"].sum()),
            "nmac_pairs": int((a["nmac_events"] > 0).sum()),
            "conflicts_detected": int(a["conflict_events"].sum()),
            "conflict_pairs": int((a["conflict_events"] > 0).sum()),
            "encounter_pairs": int(enc.sum()),
            "dcpa_min_m": float(a["min_d"][enc].min()) if enc.any() else None,
            "dcpa_median_m": float(np.median(a["min_d"][enc])) if enc.any() else None,
        }
