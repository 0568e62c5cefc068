"""Generated encounters (``swarmguard experiment encounters``): many encounters of one family flown
under each mechanism and safety setting, and what each did to safety and to the mission.

The encounters (:mod:`swarmguard.encounters`) are packed into one world, each in its own slot: slots
are farther apart than any UAV can fly in the run plus the detection distance, so no UAV ever
senses one of another encounter and the world is the encounters flown side by side. A thousand
encounters are then one simulation of a few tens of thousands of UAVs. The undisturbed time of every
swarm comes from one more world: every swarm alone in its own slot on the same route (no other
swarm, no intruder; mechanism "none", safety "off").

Measures per encounter (docs/model.md, "Generated encounters"), from every step of the run:

- collided: any pair (at least one a swarm member) inside its collision radius, checked every
  step; the distinct colliding pairs; the minimum separation within a swarm and across (to any UAV
  of another group): exact every step below ``CLOSE_RADIUS``, sampled every ``SEP_EVERY`` steps
  out to ``MEASURE_RADIUS`` (larger separations are reported as none, "farther");
- per swarm: route completed (the swarm captured its last waypoint) and when, against its
  undisturbed time; stranded members (farther than ``STRANDED_M`` from their swarm's centroid at
  the end of the run; generated swarms hold at their destination once there, so a straggler that
  finds its swarm again is not stranded), and, as a second count, the members that far when the
  swarm arrived (captured its last waypoint; at the end if it never did);
  re-formed (after the last sample a threat was within detection, its scale back within
  ``REFORM_FACTOR`` of its scale when the first threat came within detection, as in
  :mod:`.encounter`; swarms that never sensed a threat are not counted).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..encounters import DETECTION, GeneratedEncounter, generate
from ..metrics import centroid_distances, close_pairs, swarm_scale, wilson_interval
from ..neighbors import ANY, OTHER, knn, mates_and_threats, narrowed
from ..scenario import Scenario, build, parse_scenario
from ..simulate import step
from .encounter import REFORM_FACTOR

__all__ = [
    "COMPLETION_FACTOR",
    "MECHANISMS",
    "SAFETY",
    "STRANDED_M",
    "Flight",
    "fly",
    "fly_setting",
    "pack",
    "rows",
    "run",
]

MECHANISMS = ("overall", "member", "none")
SAFETY = ("off", "filter")
#: a member is stranded when, at the end of the run, it is farther from its swarm's centroid than both
#: STRANDED_M [m] and STRANDED_FACTOR times the largest member distance of the same swarm flown
#: alone (a formed swarm of 100 spans about 600 m: its edge members are not stranded)
STRANDED_M = 500.0
STRANDED_FACTOR = 1.5
#: a route counts as completed in time within this factor of the undisturbed time
COMPLETION_FACTOR = 1.5
#: separations are measured within this distance [m] (beyond it: "more than this") every
#: SEP_EVERY steps, and within CLOSE_RADIUS (every pair that can collide) every step
MEASURE_RADIUS = 200.0
CLOSE_RADIUS = 20.0
SEP_EVERY = 5
#: steps between the samples of swarm scale and threat presence (and recorded frames: FRAME_EVERY)
SCALE_EVERY = 10
FRAME_EVERY = 20
#: the packed worlds' ``simulation.safety_speed_classes``: speeds drawn at random would otherwise
#: each need their own tables
SPEED_CLASSES = 0.1
#: the worst encounters kept as trajectories per flight
KEEP_WORST = 3
#: the measures' searches narrowed from the step's pictures (:func:`fly`); False: each searched on
#: its own, as before (the tests' oracle: the same tables bit for bit)
NARROW = True


def _reach(e: GeneratedEncounter) -> float:
    """How far from its origin any UAV of ``e`` can be during the run [m]."""
    pts = [s["center"] for s in e.swarms] + [i["start"] for i in e.intruders]
    pts += [w for s in e.swarms for w in s["waypoints"]]
    far = max(math.hypot(p[0], p[1]) for p in pts)
    vmax = max([s["uav"]["speed"] for s in e.swarms] + [i["speed"] for i in e.intruders])
    spread = max(s["spread"] for s in e.swarms)
    return far + spread + vmax * e.duration


def pack(
    units: list[GeneratedEncounter], mechanism: str, safety: str, dt: float = 0.05,
    alone: bool = False, duration: float | None = None, safety_grid: int | None = None,
) -> tuple[Scenario, np.ndarray, np.ndarray]:  # fmt: skip
    """One scenario holding every encounter of ``units`` in its own slot (or, with ``alone``,
    every *swarm* of them in its own slot, intruders left out). ``duration`` [s] cuts the run
    short (default: the longest encounter's); ``safety_grid`` sets ``simulation.safety_grid``
    (default: the scenario default).

    Returns ``(scenario, slot_of_group [G], offsets [M, 2])``: the slot (encounter) of every group
    (swarms, then intruders), and each slot's offset [m].
    """
    if alone:
        parts = [([s], []) for e in units for s in e.swarms]
    else:
        parts = [(e.swarms, e.intruders) for e in units]
    reach = max(_reach(e) for e in units)
    spacing = 2.0 * reach + DETECTION + 500.0
    side = math.ceil(math.sqrt(len(parts)))
    swarms, intruders, slot_s, slot_i, offsets = [], [], [], [], []
    for m, (ss, ii) in enumerate(parts):
        ox, oy = spacing * (m % side), spacing * (m // side)
        offsets.append((ox, oy))

        def shift(p, ox=ox, oy=oy):
            return [p[0] + ox, p[1] + oy, p[2]]

        for s in ss:
            swarms.append({
                **s, "name": f"e{m}-{s['name']}", "center": shift(s["center"]),
                "waypoints": [shift(w) for w in s["waypoints"]], "mechanism": mechanism,
                "safety": safety,
            })  # fmt: skip
            slot_s.append(m)
        for it in ii:
            intruders.append({
                **it, "name": f"e{m}-{it['name']}", "start": shift(it["start"]),
                "waypoints": [shift(w) for w in it["waypoints"]],
            })  # fmt: skip
            slot_i.append(m)
    duration = max(e.duration for e in units) if duration is None else float(duration)
    raw = {
        "name": f"{units[0].family}-world",
        "simulation": {"duration": duration, "dt": dt, "planar": units[0].planar,
                       "record_interval": duration, "seed": 0,
                       "safety_speed_classes": SPEED_CLASSES},
        "swarms": swarms,
        "intruders": intruders,
    }  # fmt: skip
    if safety_grid is not None:
        raw["simulation"]["safety_grid"] = int(safety_grid)
    sc = parse_scenario(raw, "generated encounters")
    return sc, np.asarray(slot_s + slot_i, dtype=np.int64), np.asarray(offsets, dtype=float)


@dataclass(eq=False)
class Flight:
    """One packed world flown under one setting: per encounter ``[M]`` and per swarm ``[S]``."""

    family: str
    mechanism: str
    safety: str
    collided: np.ndarray
    pairs: np.ndarray
    min_within: np.ndarray
    min_across: np.ndarray
    swarm_slot: np.ndarray
    done_t: np.ndarray
    stranded: np.ndarray
    reformed: np.ndarray
    undisturbed_t: np.ndarray | None = None
    #: per member at the end of the run: distance to its swarm's centroid [m] and its swarm; per
    #: swarm the largest such distance (the final scale)
    end_dist: np.ndarray | None = None
    end_swarm: np.ndarray | None = None
    final_scale: np.ndarray | None = None
    #: per member when its swarm arrived (at the end if it never did) [m], and per swarm the
    #: members stranded then
    arrive_dist: np.ndarray | None = None
    stranded_arrival: np.ndarray | None = None
    worst: dict = field(default_factory=dict)

    def encounter_rows(self) -> list[dict]:
        """The measures of each encounter (its swarms' worst)."""
        out = []
        ratio = self.time_ratio()
        for m in range(self.collided.size):
            own = self.swarm_slot == m
            out.append({
                "family": self.family, "mechanism": self.mechanism, "safety": self.safety,
                "encounter": m, "collided": bool(self.collided[m]), "pairs": int(self.pairs[m]),
                "min_sep_within_m": _num(self.min_within[m]),
                "min_sep_across_m": _num(self.min_across[m]),
                "completed": bool(np.isfinite(self.done_t[own]).all()),
                "worst_time_ratio": _num(np.max(ratio[own])) if own.any() else None,
                "stranded": int(self.stranded[own].sum()),
                "reformed": bool(np.nan_to_num(self.reformed[own], nan=1.0).all()),
            })  # fmt: skip
        return out

    def time_ratio(self) -> np.ndarray:
        """``[S]`` time to complete / undisturbed time (inf: not completed)."""
        if self.undisturbed_t is None:
            return np.full(self.done_t.size, np.nan)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = self.done_t / self.undisturbed_t
        return np.where(np.isfinite(self.done_t), ratio, np.inf)


def _num(v) -> float | None:
    return float(v) if np.isfinite(v) else None


def fly(
    sc: Scenario, slot_of_group: np.ndarray, n_slots: int, offsets: np.ndarray | None = None,
    progress: Callable[[int, int], None] | None = None, ends: np.ndarray | None = None,
) -> Flight:  # fmt: skip
    """Fly a packed world (:func:`pack`) and measure every encounter (the module doc).

    ``ends``: ``[n_slots]`` the end of each slot's own run [s] (its encounter's ``duration``), or
    None (every slot ends with the world). The world flies as long as its longest encounter; a
    slot's route completion, re-forming and members' end distances (stranded) are measured at its
    own end, as a run of that encounter alone would measure them. Collisions and separations are
    measured over the whole world run (the shorter encounters' swarms hold longer: more exposure).
    """
    state, params = build(sc)
    n, n_sw = state.n, len(sc.swarms)
    member = ~params.scripted
    slot = slot_of_group[state.swarm]
    rc = params.collision_radius
    steps = max(1, round(sc.simulation.duration / sc.simulation.dt))
    if ends is None:
        end_k = np.full(n_slots, steps, dtype=np.int64)
    else:
        ends = np.asarray(ends, dtype=float)
        if ends.shape != (n_slots,) or not np.isfinite(ends).all() or (ends <= 0).any():
            raise ValueError(f"expected ends [{n_slots}] > 0 s, got {ends!r}")
        end_k = np.clip(np.round(ends / sc.simulation.dt).astype(np.int64), 1, steps)
    min_within = np.full(n_slots, np.inf)
    min_across = np.full(n_slots, np.inf)
    codes: list[np.ndarray] = []
    rep = np.array([int(np.argmax(state.swarm == s)) for s in range(n_sw)], dtype=np.int64)
    last = params.waypoint_last[rep]
    done_t = np.full(n_sw, np.inf)
    swarm_ids = np.where(member, state.swarm, 0)
    end_swarm = swarm_ids[member]
    arrive_dist = np.full(end_swarm.size, np.nan)  # each member's distance when its swarm arrived
    end_dist = np.full(end_swarm.size, np.nan)  # ... and at the end of its encounter's own run
    member_end_k = end_k[slot[member]]
    swarm_end_k = end_k[slot_of_group[:n_sw]]
    snap_steps = set(np.unique(end_k).tolist())
    scale_k: list[int] = []
    scales, present, frames, frame_t = [], [], [], []
    # The measures' searches are narrowed from the step's own pictures (the k nearest mates and
    # threats within detection, searched once per step at the positions measured, then handed
    # to the next step): the same neighbours as searching again (neighbors.narrowed) wherever
    # the pictures reach as far and hold as many. Else (one swarm: no threat picture) searched.
    reach = float(np.min(params.detection)) if NARROW and params.n_swarms > 1 else -1.0
    kmax = int(params.max_neighbors)

    def sense():
        if reach < 0:
            return None
        return mates_and_threats(state.pos, state.swarm, params.detection, kmax)

    def observe(k, pics):
        if k % SCALE_EVERY == 0 or k == steps:
            scale_k.append(k)
            scales.append(swarm_scale(state.pos, state.swarm, params.n_swarms)[:n_sw])
            if reach >= DETECTION:
                near = narrowed(state.pos, pics[1:], DETECTION, 1).count > 0
            else:
                near = knn(state.pos, state.swarm, DETECTION, 1, OTHER).count > 0
            present.append(
                np.bincount(state.swarm[near & member], minlength=params.n_swarms)[:n_sw] > 0
            )
        if k % FRAME_EVERY == 0 or k == steps:
            frames.append(state.pos.astype(np.float32))
            frame_t.append(state.t)

    pics = sense()
    observe(0, pics)
    for k in range(1, steps + 1):
        state = step(state, params, sensed=pics)
        pics = sense()  # this step's measures, and the next step's picture
        # every step: the close pairs (exact separations below CLOSE_RADIUS, and collisions)
        if reach >= CLOSE_RADIUS and kmax >= 2:
            near = narrowed(state.pos, pics, CLOSE_RADIUS, 2)
        else:
            near = knn(state.pos, state.swarm, CLOSE_RADIUS, 2, ANY)
        if (near.count[member] > 0).any():
            j = np.where(near.idx >= 0, near.idx, 0)
            same = (state.swarm[j] == state.swarm[:, None]) & (near.idx >= 0)
            d_in = np.where(same, near.dist, np.inf).min(axis=1)
            d_out = np.where(~same & (near.idx >= 0), near.dist, np.inf).min(axis=1)
            np.minimum.at(min_within, slot[member], d_in[member])
            np.minimum.at(min_across, slot[member], d_out[member])
            hit = close_pairs((near,), rc, member)
            if hit.size:
                codes.append(hit)
        if k % SEP_EVERY == 0:  # and the separations out to MEASURE_RADIUS
            if reach >= MEASURE_RADIUS:
                mates = narrowed(state.pos, pics[:1], MEASURE_RADIUS, 1)
                threats = narrowed(state.pos, pics[1:], MEASURE_RADIUS, 1)
            else:
                mates, threats = mates_and_threats(state.pos, state.swarm, MEASURE_RADIUS, 1)
            np.minimum.at(min_within, slot[member], mates.dist[member, 0])
            np.minimum.at(min_across, slot[member], threats.dist[member, 0])
        newly = (state.waypoint[rep] > last) & ~np.isfinite(done_t) & (k <= swarm_end_k)
        if newly.any():
            done_t[newly] = state.t
            now = newly[end_swarm]
            arrive_dist[now] = centroid_distances(state.pos[member], end_swarm, n_sw)[now]
        if k in snap_steps:
            now = member_end_k == k
            end_dist[now] = centroid_distances(state.pos[member], end_swarm, n_sw)[now]
        observe(k, pics)
        if progress is not None and (k % 20 == 0 or k == steps):
            progress(k, steps)
    pairs = np.unique(np.concatenate(codes)) if codes else np.zeros(0, np.int64)
    n_pairs = np.bincount(slot[pairs // n], minlength=n_slots)
    scales, present, scale_k = np.asarray(scales), np.asarray(present), np.asarray(scale_k)
    reformed = np.full(n_sw, np.nan)
    for s in range(n_sw):
        upto = int(np.searchsorted(scale_k, swarm_end_k[s], side="right"))  # its own run
        seen = np.flatnonzero(present[:upto, s])
        if seen.size:
            pre = scales[seen[0], s]
            reformed[s] = float((scales[seen[-1] : upto, s] <= REFORM_FACTOR * pre).any())
    # at the end of the encounter's own run, and at the swarm's arrival (at the end for one that
    # never arrived)
    arrive_dist = np.where(np.isnan(arrive_dist), end_dist, arrive_dist)
    strand = np.bincount(end_swarm[end_dist > STRANDED_M], minlength=n_sw)
    flight = Flight(
        sc.name.removesuffix("-world"), sc.swarms[0].mechanism, sc.swarms[0].safety,
        n_pairs > 0, n_pairs, min_within, min_across, slot_of_group[:n_sw], done_t, strand,
        reformed, end_dist=end_dist, end_swarm=end_swarm,
        final_scale=_max_by(end_dist, end_swarm, n_sw), arrive_dist=arrive_dist,
        stranded_arrival=np.bincount(end_swarm[arrive_dist > STRANDED_M], minlength=n_sw),
    )  # fmt: skip
    # the worst encounters as trajectories in their own frame: most pairs, then closest
    order = np.lexsort((np.minimum(min_within, min_across), -n_pairs))[:KEEP_WORST]
    pos = np.asarray(frames)
    for m in order:
        own = slot == m
        off = np.zeros(3) if offsets is None else np.r_[offsets[m], 0.0]
        flight.worst[int(m)] = (np.asarray(frame_t), pos[:, own] - off, state.swarm[own],
                                member[own], pairs[slot[pairs // n] == m])  # fmt: skip
    return flight


def stranded_against(flight: Flight, alone: Flight, arrival: bool = False) -> np.ndarray:
    """``[S]`` members of each swarm of ``flight`` stranded at the end of the run (with
    ``arrival``: when the swarm arrived, or at the end if it never did): farther from their
    swarm's centroid than both ``STRANDED_M`` and ``STRANDED_FACTOR`` times that swarm's final
    scale in the undisturbed flight ``alone`` (the same swarms, flown alone)."""
    limit = np.maximum(STRANDED_M, STRANDED_FACTOR * alone.final_scale)
    dist = flight.arrive_dist if arrival else flight.end_dist
    far = dist > limit[flight.end_swarm]
    return np.bincount(flight.end_swarm[far], minlength=limit.size)


def _max_by(values: np.ndarray, group: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(n)
    np.maximum.at(out, group, values)
    return out


def fly_setting(payload: tuple, progress: Callable[[int, int], None] | None = None) -> Flight:
    """One case of :func:`run`: ``payload = (family, n, seed, dt, mechanism, safety)`` flown
    (``mechanism`` None: every swarm alone, for the undisturbed times). Module level and
    regenerating its encounters from the seed, so it runs on any worker of the sweep engine."""
    family, n, seed, dt, mech, safety = payload
    units = generate(family, n, seed)
    if mech is None:
        sc, groups, _ = pack(units, "none", "off", dt, alone=True)
        ends = [e.duration for e in units for _ in e.swarms]  # one slot per swarm
        return fly(sc, groups, groups.size, progress=progress, ends=ends)
    sc, groups, offsets = pack(units, mech, safety, dt)
    return fly(sc, groups, len(units), offsets, progress, [e.duration for e in units])


def run(
    family: str, n: int, mechanisms=MECHANISMS, safeties=SAFETY, seed: int = 0, dt: float = 0.05,
    progress: Callable[[int, int, str], None] | None = None, scheduler: str | None = "serial",
    workers: int | None = None,
) -> list[Flight]:  # fmt: skip
    """Generate ``n`` encounters of ``family`` and fly them under every mechanism and safety
    setting (and once alone, for the undisturbed times); ``progress(done, total, label)``.

    Each setting is one case of the sweep engine (:func:`swarmguard.sweep.map_values`): the plain
    loop by default (progress per step), or ``scheduler=None`` with ``workers`` for a local Dask
    cluster, or a cluster's address (progress per setting flown)."""
    from ..sweep import SERIAL, map_values

    settings = [(None, None)] + [(m, s) for m in mechanisms for s in safeties]
    payloads = [(family, n, seed, dt, m, s) for m, s in settings]
    total = len(payloads)
    if scheduler == SERIAL:

        def report(i, label):
            if progress is None:
                return None
            return lambda k, steps: progress(i * steps + k, total * steps, label)

        flights = [
            fly_setting(p, report(i, f"{family}: {p[4] or 'undisturbed'} / {p[5] or 'off'}"))
            for i, p in enumerate(payloads)
        ]
    else:
        tick = None if progress is None else (lambda d, t: progress(d, t, f"{family}: settings"))
        flights = map_values(fly_setting, payloads, scheduler, workers, tick)
    alone, out = flights[0], flights[1:]
    for f in out:
        f.family = family
        f.undisturbed_t = alone.done_t
        f.stranded = stranded_against(f, alone)
        f.stranded_arrival = stranded_against(f, alone, arrival=True)
    return out


def rows(flights: list[Flight]) -> list[dict]:
    """The table: one row per (family, mechanism, safety)."""
    out = []
    for f in flights:
        m = f.collided.size
        k = int(f.collided.sum())
        lo, hi = wilson_interval(k, m)
        ratio = f.time_ratio()
        known = np.isfinite(f.undisturbed_t) if f.undisturbed_t is not None else ratio == ratio
        in_time = ratio[known] <= COMPLETION_FACTOR
        done = np.isfinite(ratio[known])
        met = np.isfinite(f.reformed)
        sep = np.minimum(f.min_within, f.min_across)
        out.append({
            "family": f.family, "mechanism": f.mechanism, "safety": f.safety, "encounters": m,
            "collided": k, "collision_rate": k / m if m else math.nan,
            "rate_lo95": lo, "rate_hi95": hi,
            "colliding_pairs": int(f.pairs.sum()),
            "pairs_per_collided": float(f.pairs.sum() / k) if k else 0.0,
            "min_sep_m": float(sep.min()),
            "median_min_sep_m": float(np.median(sep)),
            "min_sep_within_m": float(f.min_within.min()),
            "min_sep_across_m": float(f.min_across.min()),
            "swarms": int(known.sum()),
            "completed_in_time": float(in_time.mean()) if in_time.size else math.nan,
            "completed": float(done.mean()) if done.size else math.nan,
            "median_time_ratio": float(np.median(ratio[known][done])) if done.any() else math.nan,
            "stranded_members": int(f.stranded.sum()),
            "encounters_stranding": int(np.bincount(f.swarm_slot, f.stranded > 0, m).astype(bool).sum()),
            "stranded_at_arrival": (
                int(f.stranded_arrival.sum()) if f.stranded_arrival is not None else 0
            ),
            "reformed": float(f.reformed[met].mean()) if met.any() else math.nan,
        })  # fmt: skip
    return out
