"""The benchmark of methods (``swarmguard experiment baselines``): every controller on the same
encounters, measured the same way.

The methods (``METHODS``), each flying the same scenario with the same starts and seed:

- ``rules+hji/overall``, ``rules+hji/member``: the seed's rules under each evasion mechanism, with
  the HJI safety filter (``safety = "filter"``) protecting the NMAC volume
  (``simulation.safety_radius`` = the NMAC threshold, 10 m: to promise no NMAC the filter must
  guard it, not the 5 m collision radius; docs/model.md);
- ``mpc``: the distributed MPC baseline (``mpc-distributed``; CasADi + IPOPT), on the sets of at
  most ``max_n_mpc`` UAVs (its per-UAV NLPs make the larger ones take hours);
- ``orca``, ``mvp``, ``cbf``: the peer methods on the rules' command (mechanism "none", no HJI
  filter: the peer method is the only collision avoidance beyond the rules' dispersion).

The encounter sets:

- ``builtin``: the built-in encounters (head-on, crossing, crossing-135, intruder);
- ``generated``: ``n_generated`` encounters of each planar family of the encounter generator
  (``encounters.generate``), packed side by side in one world per family
  (``experiments.encounters.pack``);
- ``super``: the super-conflict, N UAVs evenly on a circle, each flying to its antipode, so that
  all of them meet in the centre at once (the standard stress test of conflict resolution, e.g.
  van den Berg et al. 2011, Ellerbroek's BlueSky studies), for each N of ``sizes``.

Every flight is measured every step (``conflicts.ConflictLog``): collisions (pairs closer than
their collision radius), LoS, NMAC, conflicts detected, CPA; the extra path length against the
planned route and the track cost (over the members that completed their route); the decision time
per cycle (the rules' decision from ``simulate.step``'s clock, plus the peer's own layer; the MPC's
re-plan).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..conflicts import ConflictLog, ConflictSettings, route_lengths
from ..controllers import from_scenario
from ..encounters import generate
from ..kinematics import wrap_angle
from ..scenario import Scenario, build, load_scenario, parse_scenario
from ..simulate import step
from ..state import velocity
from ..waypoints import track_heading
from .encounters import pack

__all__ = [
    "BUILTIN",
    "FAMILIES",
    "METHODS",
    "Flight",
    "fly",
    "rows",
    "run_all",
    "scenario_for",
    "super_conflict",
]

#: the methods, in table order: (name, controller, mechanism, safety)
METHODS = {
    "rules+hji/overall": ("rules", "overall", "filter"),
    "rules+hji/member": ("rules", "member", "filter"),
    "mpc": ("mpc-distributed", "member", "off"),
    "orca": ("orca", "none", "off"),
    "mvp": ("mvp", "none", "off"),
    "cbf": ("cbf", "none", "off"),
}
BUILTIN = ("head-on", "crossing", "crossing-135", "intruder")
#: the planar families of the generator (the peers and the MPC are planar)
FAMILIES = ("converging", "intruders", "sizes", "speeds", "turns")
#: the super-conflict sizes of the default run (12 min on the shared 2-core machine, 21 min
#: with the safety tables solved first; docs/results.md)
DEFAULT_SIZES = (2, 4, 8, 16, 32, 64, 100)
SPEED = 20.0  # m/s, the default airframe's
#: super-conflict: start spacing along the circle [m] (the radius grows with N) and least radius
SUPER_SPACING = 60.0
SUPER_RADIUS = 600.0
#: super-conflict: the sensing capacity is every other UAV, up to this (the schema's bound)
SUPER_MAX_NEIGHBORS = 256
DT = 0.05


def scenario_for(raw: dict, method: str, protect: float | None = None) -> Scenario:
    """The scenario dict ``raw`` flown by ``method`` (``METHODS``): the controller, and every
    swarm's mechanism and safety setting. A method with the HJI filter protects ``protect`` [m]
    (``simulation.safety_radius``; None: the collision radius)."""
    controller, mechanism, safety = METHODS[method]
    out = {**raw, "controller": controller}
    if safety == "filter" and protect is not None:
        out["simulation"] = {**raw.get("simulation", {}), "safety_radius": float(protect)}
    out["swarms"] = [{**s, "mechanism": mechanism, "safety": safety} for s in raw["swarms"]]
    return parse_scenario(out, f"{raw.get('name', 'scenario')} ({method})")


def super_conflict(n: int, seed: int = 0) -> dict:
    """The super-conflict of ``n`` UAVs as a scenario dict: one single-UAV swarm per UAV, evenly
    on a circle of radius max(SUPER_RADIUS, n SUPER_SPACING / 2π), heading for the antipode (its
    waypoint). The angular positions and headings are jittered by up to ±0.5° (drawn from
    ``seed``, the same for every method) so that no method is handed an exactly symmetric tie.
    Every UAV senses all the others (``simulation.max_neighbors`` = n − 1, at most
    :data:`SUPER_MAX_NEIGHBORS`): the k-nearest picture's truncation is not what is measured."""
    rng = np.random.default_rng([seed, n])
    radius = max(SUPER_RADIUS, n * SUPER_SPACING / (2.0 * math.pi))
    jitter = np.radians(rng.uniform(-0.5, 0.5, size=(n, 2)))
    swarms = []
    for k in range(n):
        a = 2.0 * math.pi * k / n + jitter[k, 0]
        start = [radius * math.cos(a), radius * math.sin(a), 100.0]
        goal = [-start[0], -start[1], 100.0]
        heading = math.degrees(a + math.pi + jitter[k, 1])
        swarms.append({
            "name": f"uav{k}", "count": 1, "center": start, "spread": 0.0,
            "heading_deg": (heading + 180.0) % 360.0 - 180.0, "waypoints": [goal],
            "capture_radius": 50.0,
        })  # fmt: skip
    duration = 1.5 * 2.0 * radius / SPEED + 20.0
    # every UAV senses every other within detection (the seed's model; at most the schema's 256):
    # with the default 12 nearest, the crowd in the centre hid the pairs closing head-on from
    # 150 m behind nearer, harmless ones (N = 128: a collision, both UAVs sensing each other only
    # at 52 m, deep in the unavoidable set; docs/results.md)
    return {
        "name": f"super-{n}",
        "description": f"{n} UAVs on a circle of {radius:.0f} m, each flying to its antipode.",
        "simulation": {"duration": round(duration, 1), "dt": DT, "seed": int(seed),
                       "planar": True, "record_interval": round(duration, 1),
                       "max_neighbors": max(1, min(n - 1, SUPER_MAX_NEIGHBORS))},
        "swarms": swarms,
    }  # fmt: skip


@dataclass(eq=False)
class Flight:
    """One (set, case, method) flight and its measures."""

    set: str
    case: str
    method: str
    n_uav: int
    conflicts: dict
    collisions: int
    encounters: int
    encounters_collided: int
    min_sep_m: float
    completed: float
    extra_path_pct: float
    track_cost: float
    decision_ms: np.ndarray
    wall_s: float
    controller: dict = field(default_factory=dict)

    def row(self) -> dict:
        c, t = self.conflicts, self.decision_ms
        ctrl = self.controller
        return {
            "set": self.set, "case": self.case, "method": self.method, "n_uav": self.n_uav,
            "encounters": self.encounters, "encounters_collided": self.encounters_collided,
            "collision_pairs": self.collisions, "nmac_events": c["nmac_events"],
            "los_events": c["los_events"], "los_time_s": c["los_time_s"],
            "los_max_depth_m": c["los_max_depth_m"], "conflicts_detected": c["conflicts_detected"],
            "min_sep_m": self.min_sep_m,
            "dcpa_median_m": math.nan if c["dcpa_median_m"] is None else c["dcpa_median_m"],
            "completed": self.completed, "extra_path_pct": self.extra_path_pct,
            "track_cost_rad_s": self.track_cost,
            "decision_median_ms": float(np.median(t)) if t.size else math.nan,
            "decision_p90_ms": float(np.percentile(t, 90)) if t.size else math.nan,
            "cbf_qp_infeasible": int(ctrl.get("qp_infeasible", 0)),
            "mpc_failures": int(ctrl.get("solver_failures", 0)) if self.method == "mpc" else 0,
            "wall_s": self.wall_s,
        }  # fmt: skip


def fly(
    sc: Scenario, set_name: str, case: str, method: str, settings: ConflictSettings,
    slot_of_group: np.ndarray | None = None, n_slots: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> Flight:  # fmt: skip
    """Fly ``sc`` and measure it every step (the module doc). ``slot_of_group`` ``[G]``: the
    encounter of each group of a packed world (None: one encounter)."""
    state, params = build(sc)
    ctrl = from_scenario(sc, state, params)
    member = ~np.asarray(params.scripted, bool)
    log = ConflictLog(settings, state.swarm, member)
    planned = route_lengths(
        params.route_origin, params.waypoints, params.waypoint_first, params.waypoint_last,
        params.capture_radius,
    )  # fmt: skip
    n = state.n
    length, track = np.zeros(n), np.zeros(n)
    done_path, done_t = np.full(n, np.nan), np.full(n, np.nan)
    steps = max(1, round(sc.simulation.duration / sc.simulation.dt))
    clock: list[float] = []
    has_route = params.waypoints.shape[0] > 0
    t0 = time.perf_counter()
    log.update(state.t, state.pos, velocity(state.psi, state.gamma) * state.speed[:, None])
    for k in range(1, steps + 1):
        new = step(state, params, controller=ctrl, clock=clock)
        length += state.speed * params.dt
        if has_route:
            leg = track_heading(state.waypoint, params)
            track += np.abs(wrap_angle(state.psi - leg)) * params.dt
        state = new
        finished = np.isnan(done_t) & (state.waypoint > params.waypoint_last)
        done_path[finished], done_t[finished] = length[finished], state.t
        log.update(state.t, state.pos, velocity(state.psi, state.gamma) * state.speed[:, None])
        if progress is not None and (k % 50 == 0 or k == steps):
            progress(k, steps)
    wall = time.perf_counter() - t0
    # decision time per cycle: the MPC's re-plans; the rules' decision (plus a peer's layer)
    rules_t = np.asarray(clock, float)
    if ctrl is None:
        decision = rules_t
    elif getattr(ctrl, "uses_rules", False):
        decision = rules_t + np.asarray(ctrl.cycle_times, float)
    else:
        decision = np.asarray(ctrl.cycle_times, float)
    # collisions: pairs closer than their collision radius (every pair within S is logged)
    rc = params.collision_radius
    codes, dmin = log.codes, log.arr["min_d"]
    i, j = codes // n, codes % n
    hit = dmin < np.maximum(rc[i], rc[j])
    slot = (
        np.zeros(int(state.swarm.max()) + 1, np.int64) if slot_of_group is None else slot_of_group
    )
    collided = np.zeros(n_slots, bool)
    collided[slot[state.swarm[i[hit]]]] = True
    routed = member & np.isfinite(planned)
    done = routed & np.isfinite(done_path)
    rel = (done_path[done] - planned[done]) / np.maximum(planned[done], 1e-9)
    cost = track[done] / np.maximum(done_t[done], 1e-9)
    counted = member[i] | member[j]
    return Flight(
        set_name, case, method, n, log.summary(), int(hit.sum()), n_slots, int(collided.sum()),
        float(dmin[counted].min(initial=math.inf)),
        float(done.sum() / routed.sum()) if routed.any() else math.nan,
        float(100.0 * rel.mean()) if done.any() else math.nan,
        float(cost.mean()) if done.any() else math.nan, decision * 1e3, wall,
        {} if ctrl is None else ctrl.summary(),
    )  # fmt: skip


def _cases(
    builtin: Sequence[str], families: Sequence[str], n_generated: int, sizes: Sequence[int],
    seed: int, max_duration: float | None,
) -> list[tuple[str, str, dict, np.ndarray | None, int]]:  # fmt: skip
    """Every encounter set as (set, case, scenario dict, slot of each group, encounters)."""
    out = []
    for name in builtin:
        raw = load_scenario(name, {"simulation.seed": seed}).model_dump()
        out.append(("builtin", name, raw, None, 1))
    for fam in families:
        units = generate(fam, n_generated, seed)
        sc, groups, _ = pack(units, "none", "off", DT)
        out.append(("generated", fam, sc.model_dump(), groups, len(units)))
    for n in sizes:
        out.append(("super", f"N={n}", super_conflict(n, seed), None, 1))
    if max_duration is not None:  # every flight cut short (for quick looks and tests)
        for case in out:
            sim = case[2]["simulation"]
            sim["duration"] = min(float(sim["duration"]), float(max_duration))
            sim["record_interval"] = min(float(sim["record_interval"]), sim["duration"])
    return out


def _n_uav(raw: dict) -> int:
    return sum(s["count"] for s in raw["swarms"]) + len(raw.get("intruders", []))


def run_all(
    methods: Sequence[str] = tuple(METHODS), builtin: Sequence[str] = BUILTIN,
    families: Sequence[str] = ("converging", "intruders"), n_generated: int = 3,
    sizes: Sequence[int] = DEFAULT_SIZES, max_n_mpc: int = 8, seed: int = 0,
    max_duration: float | None = None, settings: ConflictSettings | None = None,
    progress: Callable[[int, int, str], None] | None = None, safety_radius: float | None = None,
) -> list[Flight]:  # fmt: skip
    """Fly every method on every encounter set (the module doc); ``progress(done, total, label)``
    after each flight. The MPC flies only the cases of at most ``max_n_mpc`` UAVs;
    ``max_duration`` [s] cuts every flight short (None: each case's own duration). The HJI filter
    protects ``safety_radius`` [m] (None: the NMAC threshold of ``settings``)."""
    settings = settings or ConflictSettings()
    protect = settings.nmac if safety_radius is None else float(safety_radius)
    cases = _cases(builtin, families, n_generated, sizes, seed, max_duration)
    jobs = [(c, m) for c in cases for m in methods if m != "mpc" or _n_uav(c[2]) <= max_n_mpc]
    out = []
    for k, ((set_name, case, raw, groups, n_enc), method) in enumerate(jobs):
        sc = scenario_for(raw, method, protect)
        out.append(fly(sc, set_name, case, method, settings, groups, n_enc))
        if progress is not None:
            progress(k + 1, len(jobs), f"{set_name} {case} {method}")
    return out


def rows(flights: Sequence[Flight]) -> list[dict]:
    """The table: one row per flight."""
    return [f.row() for f in flights]


def totals(flights: Sequence[Flight]) -> list[dict]:
    """Per (set, method): the sums of the safety counts and the means of the efficiency measures
    over the set's cases."""
    out = []
    keys = dict.fromkeys((f.set, f.method) for f in flights)
    for set_name, method in keys:
        fs = [f.row() for f in flights if f.set == set_name and f.method == method]

        def mean(key, fs=fs):
            v = [r[key] for r in fs if np.isfinite(r[key])]
            return float(np.mean(v)) if v else math.nan

        out.append({
            "set": set_name, "method": method, "cases": len(fs),
            "encounters": sum(r["encounters"] for r in fs),
            "encounters_collided": sum(r["encounters_collided"] for r in fs),
            "collision_pairs": sum(r["collision_pairs"] for r in fs),
            "nmac_events": sum(r["nmac_events"] for r in fs),
            "los_events": sum(r["los_events"] for r in fs),
            "los_time_s": sum(r["los_time_s"] for r in fs),
            "min_sep_m": min(r["min_sep_m"] for r in fs),
            "completed": mean("completed"), "extra_path_pct": mean("extra_path_pct"),
            "track_cost_rad_s": mean("track_cost_rad_s"),
            "decision_median_ms": mean("decision_median_ms"),
        })  # fmt: skip
    return out


def __getattr__(name: str):
    # the figures (``plots/baselines.py``), imported when asked for, so flying needs no matplotlib
    if name == "save_figures":
        from ..plots.baselines import save_baselines_figures

        return save_baselines_figures
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
