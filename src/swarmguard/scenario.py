"""Scenarios: TOML files -> validated records -> initial state and per-UAV parameters.

A scenario is a TOML file (built-ins ship in ``swarmguard/scenarios/``). It is validated as a whole
before anything runs: an unknown key, a wrong type, a non-positive speed or distance, distances out of
order, a negative weight, NaN, or N < 1 raise :class:`ScenarioError` naming the key, the value and what
was expected. Values a swarm leaves out come from the file's ``[defaults]`` table, then from the
built-in defaults below (their sources are given in docs/model.md).
"""

from __future__ import annotations

import copy
import itertools
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_serializer

from .kinematics import gamma_rate_limit, psi_rate_limit, wrap_angle
from .mechanisms import MECHANISMS
from .params import FlightParams
from .rules import RULE_NAMES
from .simulate import draw_partners
from .state import SwarmState

__all__ = [
    "Scenario",
    "ScenarioError",
    "build",
    "builtin_scenarios",
    "load_scenario",
    "parse_scenario",
    "schedule",
]


class ScenarioError(ValueError):
    """A scenario value is wrong: ``key`` (dotted path), the ``value`` given, what was ``expected``."""

    def __init__(self, key: str, value: Any, expected: str, source: str = "") -> None:
        self.key, self.value, self.expected, self.source = key, value, expected, source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{key}: expected {expected}, got {value!r}")


#: a point [x, y, z] in m
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class UAVConfig(_Model):
    """Airframe of one swarm's UAVs (seed 2.2). Units: m/s, 1/s, degrees, g, m."""

    speed: float = Field(20.0, gt=0)
    k_psi: float = Field(1.0, gt=0)
    k_gamma: float = Field(1.0, gt=0)
    max_roll_deg: float = Field(60.0, gt=0, lt=90)
    load_factor_yaw: float = Field(3.0, gt=0)
    load_factor_pitch: float = Field(2.5, gt=1)
    min_turn_radius: float = Field(30.0, gt=0)
    max_path_angle_deg: float = Field(30.0, ge=0, lt=90)


class DistancesConfig(_Model):
    """Sensing and separation distances [m] (seed 2.2 and 3.2).

    Order required: detection > extended > evasion > min_interval > collision_radius, and
    min_interval <= expanded_interval < detection.
    """

    detection: float = Field(500.0, gt=0)
    extended: float = Field(300.0, gt=0)
    evasion: float = Field(150.0, gt=0)
    min_interval: float = Field(60.0, gt=0)
    expanded_interval: float = Field(120.0, gt=0)
    collision_radius: float = Field(5.0, gt=0)


class WeightsConfig(_Model):
    """Normal-flight rule weights (seed eqs 8–9), >= 0. One field per rule of ``rules.RULES``."""

    cohesion: float = Field(0.5, ge=0)
    following: float = Field(0.25, ge=0)
    homing: float = Field(1.0, ge=0)
    dispersion: float = Field(10.0, ge=0)
    alliance: float = Field(1.0, ge=0)
    evasion: float = Field(0.0, ge=0)


class OverallWeightsConfig(WeightsConfig):
    """Weights while the overall mechanism evades (§3.1): a large cohesion weight."""

    cohesion: float = Field(2.0, ge=0)
    following: float = Field(0.0, ge=0)
    homing: float = Field(0.5, ge=0)
    dispersion: float = Field(10.0, ge=0)
    alliance: float = Field(2.0, ge=0)
    evasion: float = Field(20.0, ge=0)


class MemberWeightsConfig(WeightsConfig):
    """Weights while the member mechanism evades (§3.2): cohesion reduced."""

    cohesion: float = Field(0.1, ge=0)
    following: float = Field(0.0, ge=0)
    homing: float = Field(1.0, ge=0)
    dispersion: float = Field(10.0, ge=0)
    alliance: float = Field(0.5, ge=0)
    evasion: float = Field(20.0, ge=0)


class SwarmConfig(_Model):
    """One swarm: size, initial scatter, route and its UAV/distance/weight tables."""

    name: str = "swarm"
    count: int = Field(10, ge=1)
    center: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 100.0])
    spread: float = Field(200.0, ge=0)
    heading_deg: float = 0.0
    heading_spread_deg: float = Field(0.0, ge=0, le=180)
    waypoints: list[Vec3] = Field(default_factory=list)
    capture_radius: float = Field(100.0, gt=0)
    lookahead: float = Field(0.0, ge=0)
    mechanism: Literal["none", "overall", "member"] = "none"
    safety: Literal["off", "filter"] = "off"
    uav: UAVConfig = UAVConfig()
    distances: DistancesConfig = DistancesConfig()
    weights: WeightsConfig = WeightsConfig()
    weights_overall: OverallWeightsConfig = OverallWeightsConfig()
    weights_member: MemberWeightsConfig = MemberWeightsConfig()


class IntruderConfig(_Model):
    """A non-cooperative UAV: flies a fixed track or a scripted turn, obeys no rule."""

    name: str = "intruder"
    start: Vec3
    heading_deg: float = 0.0
    speed: float = Field(20.0, gt=0)
    turn_rate_deg_s: float = 0.0
    turn_start: float = Field(0.0, ge=0)
    turn_end: float | None = Field(None, ge=0)
    collision_radius: float = Field(5.0, gt=0)


class SimulationConfig(_Model):
    """Time and sensing settings of a run."""

    duration: float = Field(120.0, gt=0)
    dt: float = Field(0.05, gt=0)
    seed: int = Field(0, ge=0)
    planar: bool = True
    record_interval: float = Field(0.5, gt=0)
    metrics_interval: float | None = Field(None, gt=0)
    max_neighbors: int = Field(12, ge=1, le=256)
    safety_grid: int = Field(41, ge=11, le=201)
    safety_preset: Literal["low", "medium", "high"] = "medium"
    safety_margin: float = Field(2.0, ge=0)
    follow_redraw: float = Field(5.0, gt=0)


class MPCConfig(_Model):
    """Options of the model-predictive controllers (``controllers/mpc.py``, docs/model.md)."""

    horizon: int = Field(12, ge=1, le=100)
    step: float = Field(0.5, gt=0)
    separation: float = Field(20.0, gt=0)
    max_neighbors: int = Field(6, ge=0, le=64)
    max_threats: int = Field(4, ge=0, le=64)
    w_homing: float = Field(1.0, ge=0)
    w_cohesion: float = Field(0.5, ge=0)
    w_dispersion: float = Field(10.0, ge=0)
    w_effort: float = Field(0.1, ge=0)
    w_slack: float = Field(1000.0, ge=0)
    max_iter: int = Field(100, ge=0)
    tol: float = Field(1e-4, gt=0)


class Scenario(_Model):
    """A whole scenario file, validated."""

    name: str = "scenario"
    description: str = ""
    #: who flies the swarms: the rules, or a model-predictive baseline (seed §5.3)
    controller: Literal["rules", "mpc-central", "mpc-distributed"] = "rules"
    simulation: SimulationConfig = SimulationConfig()
    mpc: MPCConfig = MPCConfig()
    defaults: dict[str, Any] = Field(default_factory=dict)
    swarms: list[SwarmConfig] = Field(min_length=1)
    intruders: list[IntruderConfig] = Field(default_factory=list)

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        # the controller keys appear only when they differ from the default, so a rules run's
        # resolved scenario is written as before
        out = handler(self)
        if out.get("controller") == "rules":
            out.pop("controller")
        if "mpc" in out and self.mpc == MPCConfig():
            out.pop("mpc")
        return out

    @property
    def n_uav(self) -> int:
        """UAVs in the run: swarm members and intruders."""
        return sum(s.count for s in self.swarms) + len(self.intruders)

    @property
    def group_names(self) -> list[str]:
        """Names of the swarms, then of the intruders: the run's groups by id."""
        return [s.name for s in self.swarms] + [i.name for i in self.intruders]


assert tuple(WeightsConfig.model_fields) == RULE_NAMES, "WeightsConfig must list every rule"

_SUBTABLES = {
    "uav": UAVConfig,
    "distances": DistancesConfig,
    "weights": WeightsConfig,
    "weights_overall": OverallWeightsConfig,
    "weights_member": MemberWeightsConfig,
}


def _key(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _expected(err: dict) -> str:
    kind, ctx = err["type"], err.get("ctx", {})
    if kind == "extra_forbidden":
        return "no such key (check the spelling)"
    if kind == "missing":
        return "a value (this key is required)"
    bounds = {
        "greater_than": ">",
        "greater_than_equal": ">=",
        "less_than": "<",
        "less_than_equal": "<=",
    }
    for name, op in bounds.items():
        if kind == name:
            return f"a number {op} {next(iter(ctx.values()))}"
    if kind == "finite_number":
        return "a finite number (not NaN or inf)"
    if kind == "too_short":
        return f"at least {ctx.get('min_length')} entries"
    return err["msg"][0].lower() + err["msg"][1:]


def _merge_defaults(raw: dict[str, Any], source: str) -> dict[str, Any]:
    """Fill each swarm's uav/distances/weights tables from the file's ``[defaults]`` table."""
    raw = copy.deepcopy(raw)
    defaults = raw.get("defaults", {})
    if not isinstance(defaults, dict):
        raise ScenarioError("defaults", defaults, "a table", source)
    for key in defaults:
        if key not in _SUBTABLES:
            raise ScenarioError(
                f"defaults.{key}", defaults[key], f"one of {sorted(_SUBTABLES)}", source
            )
    swarms = raw.get("swarms")
    if isinstance(swarms, list):
        for s in swarms:
            if not isinstance(s, dict):
                continue
            for key, table in defaults.items():
                if not isinstance(table, dict):
                    raise ScenarioError(f"defaults.{key}", table, "a table", source)
                own = s.get(key, {})
                if isinstance(own, dict):
                    s[key] = {**table, **own}
    return raw


def parse_scenario(raw: dict[str, Any], source: str = "") -> Scenario:
    """Validate a scenario given as a dict (as parsed from TOML)."""
    merged = _merge_defaults(raw, source)
    try:
        sc = Scenario.model_validate(merged)
    except ValidationError as exc:
        err = exc.errors()[0]
        raise ScenarioError(_key(err["loc"]), err.get("input"), _expected(err), source) from None
    _check_relations(sc, source)
    return sc


def _check_relations(sc: Scenario, source: str) -> None:
    sim = sc.simulation
    if sim.dt > sim.duration:
        raise ScenarioError("simulation.dt", sim.dt, f"dt <= duration ({sim.duration} s)", source)
    if sim.record_interval < sim.dt:
        raise ScenarioError(
            "simulation.record_interval", sim.record_interval, f">= dt ({sim.dt} s)", source
        )
    if sim.metrics_interval is not None and sim.metrics_interval < sim.dt:
        raise ScenarioError(
            "simulation.metrics_interval", sim.metrics_interval, f">= dt ({sim.dt} s)", source
        )
    if sc.controller != "rules":
        if not sim.planar:
            raise ScenarioError(
                "controller", sc.controller, "'rules' when simulation.planar = false "
                "(the MPC controllers are planar)", source,
            )  # fmt: skip
        m = sc.mpc.step / sim.dt
        if abs(m - round(m)) > 1e-6 or round(m) < 1:
            raise ScenarioError(
                "mpc.step", sc.mpc.step, f"a whole multiple of simulation.dt ({sim.dt} s)", source
            )
        for i, s in enumerate(sc.swarms):
            if s.safety != "off":
                raise ScenarioError(
                    f"swarms[{i}].safety", s.safety, f"'off' with controller {sc.controller!r}",
                    source,
                )  # fmt: skip
    for i, s in enumerate(sc.swarms):
        d = s.distances
        chain = ["detection", "extended", "evasion", "min_interval", "collision_radius"]
        for hi, lo in itertools.pairwise(chain):
            if not getattr(d, lo) < getattr(d, hi):
                raise ScenarioError(
                    f"swarms[{i}].distances.{lo}",
                    getattr(d, lo),
                    f"{lo} < {hi} ({getattr(d, hi)} m)",
                    source,
                )
        if not d.min_interval <= d.expanded_interval < d.detection:
            raise ScenarioError(
                f"swarms[{i}].distances.expanded_interval",
                d.expanded_interval,
                f"min_interval ({d.min_interval} m) <= expanded_interval < detection "
                f"({d.detection} m)",
                source,
            )
        dim = 2 if sim.planar else 3
        side = _lattice_side(s.count, dim)
        spacing = s.spread / side
        if s.count > 1 and 0.4 * spacing <= d.collision_radius:
            need = d.collision_radius / 0.4 * side
            raise ScenarioError(
                f"swarms[{i}].spread",
                s.spread,
                f"spread > {need:.1f} m so {s.count} UAVs can start outside the collision radius",
                source,
            )
        if sim.planar:
            for w, wp in enumerate(s.waypoints):
                if wp[2] != s.center[2]:
                    raise ScenarioError(
                        f"swarms[{i}].waypoints[{w}]",
                        list(wp),
                        f"altitude z = {s.center[2]} (the swarm's, since simulation.planar = true)",
                        source,
                    )


def builtin_scenarios() -> dict[str, str]:
    """Built-in scenario names -> one-line descriptions."""
    out = {}
    for f in sorted(resources.files("swarmguard.scenarios").iterdir(), key=lambda p: p.name):
        if f.name.endswith(".toml"):
            out[f.name[:-5]] = tomllib.loads(f.read_text()).get("description", "")
    return out


def load_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Load a built-in scenario by name, or a TOML file by path, and validate it.

    Args:
        overrides: dotted keys to set before validation, e.g. ``{"simulation.seed": 3}``.
    """
    path = Path(name_or_path)
    name = str(name_or_path)
    builtins = resources.files("swarmguard.scenarios")
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ScenarioError("scenario", name, "an existing TOML file or a built-in name")
        text, source = path.read_text(), str(path)
    elif builtins.joinpath(f"{name}.toml").is_file():
        text, source = builtins.joinpath(f"{name}.toml").read_text(), name
    else:
        raise ScenarioError(
            "scenario", name, f"a TOML file or one of: {', '.join(builtin_scenarios())}"
        )
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("toml", source, f"valid TOML ({exc})") from None
    for key, value in (overrides or {}).items():
        node = raw
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return parse_scenario(raw, source)


def _lattice_side(count: int, dim: int) -> int:
    """Points per side of the smallest square (cube) lattice holding ``count`` UAVs."""
    return max(1, math.ceil(count ** (1.0 / dim) - 1e-9))


def _initial_positions(s: SwarmConfig, dim: int, rng: np.random.Generator) -> np.ndarray:
    """Jittered lattice in a square (cube) of side ``spread``: no two start closer than 0.4 spacing."""
    m = _lattice_side(s.count, dim)
    h = s.spread / m
    axes = [(np.arange(m) + 0.5) * h - 0.5 * s.spread] * dim
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    pick = grid[rng.permutation(grid.shape[0])[: s.count]]
    pick = pick + rng.uniform(-0.3 * h, 0.3 * h, size=pick.shape)
    pos = np.tile(np.asarray(s.center, dtype=float), (s.count, 1))
    pos[:, :dim] += pick
    return pos


def build(sc: Scenario) -> tuple[SwarmState, FlightParams]:
    """Initial state and per-UAV parameters of a validated scenario (deterministic in its seed)."""
    sim = sc.simulation
    rng = np.random.default_rng([sim.seed, 0xB111])
    dim = 2 if sim.planar else 3
    pos, psi, swarm, wp, wp_last, wps = [], [], [], [], [], []
    per_uav: dict[str, list] = {
        k: []
        for k in (
            "k_psi k_gamma psi_rate_max gamma_rate_max gamma_max detection min_interval "
            "collision_radius capture_radius speed lookahead extended evasion expanded_interval"
        ).split()
    }
    weights, w_overall, w_member, mech, first_wp, origin = [], [], [], [], [], []
    for sid, s in enumerate(sc.swarms):
        n, u, d = s.count, s.uav, s.distances
        pos.append(_initial_positions(s, dim, rng))
        psi.append(np.radians(s.heading_deg + rng.uniform(-1, 1, n) * s.heading_spread_deg))
        swarm.append(np.full(n, sid, dtype=np.int64))
        first = len(wps)
        wps.extend(list(map(list, s.waypoints)))
        wp.append(np.full(n, first if s.waypoints else -1, dtype=np.int64))
        first_wp.append(np.full(n, first if s.waypoints else -1, dtype=np.int64))
        origin.append(np.tile(np.asarray(s.center, dtype=float), (n, 1)))
        wp_last.append(np.full(n, len(wps) - 1 if s.waypoints else -1, dtype=np.int64))
        values = {
            "k_psi": u.k_psi,
            "k_gamma": u.k_gamma,
            "psi_rate_max": psi_rate_limit(
                u.speed, u.max_roll_deg, u.load_factor_yaw, u.min_turn_radius
            ),
            "gamma_rate_max": gamma_rate_limit(u.speed, u.load_factor_pitch, u.min_turn_radius),
            "gamma_max": math.radians(u.max_path_angle_deg),
            "detection": d.detection,
            "min_interval": d.min_interval,
            "collision_radius": d.collision_radius,
            "capture_radius": s.capture_radius,
            "speed": u.speed,
            "lookahead": s.lookahead,
            "extended": d.extended,
            "evasion": d.evasion,
            "expanded_interval": d.expanded_interval,
        }
        for k, v in values.items():
            per_uav[k].append(np.full(n, float(v)))
        weights.append(np.tile([getattr(s.weights, r) for r in RULE_NAMES], (n, 1)))
        w_overall.append(np.tile([getattr(s.weights_overall, r) for r in RULE_NAMES], (n, 1)))
        w_member.append(np.tile([getattr(s.weights_member, r) for r in RULE_NAMES], (n, 1)))
        mech.append(np.full(n, MECHANISMS.index(s.mechanism), dtype=np.int8))
    # intruders: one-UAV groups after the swarms, no rule weights, a scripted turn-rate schedule
    base = DistancesConfig()
    scripted, rate, window = [np.zeros(sc.n_uav - len(sc.intruders), bool)], [], []
    for k, it in enumerate(sc.intruders):
        sid = len(sc.swarms) + k
        pos.append(np.asarray([it.start], dtype=float))
        psi.append(np.radians([it.heading_deg]))
        swarm.append(np.array([sid], dtype=np.int64))
        wp.append(np.array([-1]))
        wp_last.append(np.array([-1]))
        first_wp.append(np.array([-1]))
        origin.append(np.asarray([it.start], dtype=float))
        values = {
            "k_psi": 1.0, "k_gamma": 1.0, "psi_rate_max": 10.0, "gamma_rate_max": 10.0,
            "gamma_max": 0.0, "detection": base.detection, "min_interval": base.min_interval,
            "collision_radius": it.collision_radius, "capture_radius": 1.0, "speed": it.speed,
            "lookahead": 0.0, "extended": base.extended, "evasion": base.evasion,
            "expanded_interval": base.expanded_interval,
        }  # fmt: skip
        for key, v in values.items():
            per_uav[key].append(np.array([float(v)]))
        for table in (weights, w_overall, w_member):
            table.append(np.zeros((1, len(RULE_NAMES))))
        mech.append(np.zeros(1, dtype=np.int8))
        scripted.append(np.ones(1, bool))
        rate.append(math.radians(it.turn_rate_deg_s))
        end = math.inf if it.turn_end is None else it.turn_end
        window.append([it.turn_start, end])
    n_members = sc.n_uav - len(sc.intruders)
    scripted_rate = np.concatenate([np.zeros(n_members), np.asarray(rate, dtype=float)])
    scripted_window = np.concatenate(
        [np.zeros((n_members, 2)), np.asarray(window, dtype=float).reshape(-1, 2)]
    )
    arr = {k: np.concatenate(v) for k, v in per_uav.items()}
    swarm_ids = np.concatenate(swarm)
    n_total = swarm_ids.size
    state = SwarmState(
        t=0.0,
        step=0,
        pos=np.concatenate(pos),
        psi=wrap_angle(np.concatenate(psi)),
        gamma=np.zeros(n_total),
        speed=arr.pop("speed"),
        swarm=swarm_ids,
        waypoint=np.concatenate(wp),
        partner=draw_partners(swarm_ids, sim.seed, 0),
    )
    params = FlightParams(
        dt=float(sim.dt),
        planar=bool(sim.planar),
        max_neighbors=int(sim.max_neighbors),
        follow_redraw_steps=max(1, round(sim.follow_redraw / sim.dt)),
        seed=int(sim.seed),
        n_swarms=len(sc.swarms) + len(sc.intruders),
        rule_names=RULE_NAMES,
        weights=np.concatenate(weights).astype(float),
        waypoints=np.asarray(wps, dtype=float).reshape(-1, 3),
        waypoint_last=np.concatenate(wp_last),
        waypoint_first=np.concatenate(first_wp),
        route_origin=np.concatenate(origin),
        mechanism=np.concatenate(mech),
        weights_overall=np.concatenate(w_overall).astype(float),
        weights_member=np.concatenate(w_member).astype(float),
        scripted=np.concatenate(scripted),
        scripted_rate=scripted_rate,
        scripted_window=scripted_window,
        safety_on=np.concatenate(
            [np.full(s.count, s.safety == "filter") for s in sc.swarms]
            + [np.zeros(len(sc.intruders), bool)]
        ),
        safety_tables=_safety_tables(sc),
        **arr,
    )
    return state, params


def _safety_tables(sc: Scenario):
    """The pair tables of the decision layer, from the on-disk cache (None if no swarm filters).

    One table serves every filtering swarm: the UAV is the slowest-turning filtering airframe, the
    other the fastest and most agile UAV of the scenario (the worst case). The collision radius is
    inflated by ``simulation.safety_margin``, and by at least one grid cell's diagonal in the
    plane, against the grid's discretisation. Off the plane,
    pairs at least :func:`~swarmguard.safety.vertical_clearance` apart in altitude are free.
    """
    filtering = [s for s in sc.swarms if s.safety == "filter"]
    if not filtering:
        return None
    from .reach import Air3D, Grid, conflict
    from .reach.cache import cached_domain
    from .safety import SafetyTables, vertical_clearance

    def rate(s):
        u = s.uav
        return psi_rate_limit(u.speed, u.max_roll_deg, u.load_factor_yaw, u.min_turn_radius)

    va = max(s.uav.speed for s in filtering)
    ua = min(rate(s) for s in filtering)
    vb = max([s.uav.speed for s in sc.swarms] + [i.speed for i in sc.intruders])
    ub = max(
        [rate(s) for s in sc.swarms] + [abs(math.radians(i.turn_rate_deg_s)) for i in sc.intruders]
    )
    radius = max(s.distances.collision_radius for s in sc.swarms)
    horizon = 2.0 * math.pi / max(ua, 1e-6) / 2.0  # half a full turn of the UAV
    # the box holds the unavoidable set with room to spare: for near-equal airframes it reaches
    # about 2.4 turn radii ahead, 0.8 to the side and 0.1 behind (docs/model.md §10); beyond the
    # box a pair is free. It is capped by how far the pair can close within the horizon.
    reach_len = (va + vb) * horizon
    rho = max(va / max(ua, 1e-6), vb / max(ub, 1e-6))  # the larger turn radius [m]
    ahead, behind = min(reach_len, 3.5 * rho), min(0.25 * reach_len, 0.75 * rho)
    side = min(0.6 * reach_len, 1.5 * rho)
    n = sc.simulation.safety_grid

    def grid_for(r: float):
        lo, hi = [-r - behind, -r - side, 0.0], [r + ahead, r + side, 2.0 * math.pi]
        return Grid.from_bounds(lo, hi, (n, n, n), (False, False, True))

    # the tables' radius is inflated by the margin, and by at least one cell's diagonal in the
    # plane: a filter on a grid is accurate only to about a cell (docs/model.md §10)
    margin = sc.simulation.safety_margin
    cell = float(np.hypot(*grid_for(radius + margin).spacing[:2]))
    r = radius + max(margin, cell)
    grid = grid_for(r)
    dyn = Air3D(va=va, vb=vb, u_bound=ua, d_bound=max(ub, 1e-9))
    dom, _ = cached_domain(grid, dyn, r, horizon, sc.simulation.safety_preset)
    clear = math.inf  # planar: every pair shares one altitude
    if not sc.simulation.planar:
        # intruders fly level (gamma_max 0); the climbing UAV is the steepest of the scenario
        climb = max(
            s.uav.speed * math.sin(math.radians(s.uav.max_path_angle_deg)) for s in sc.swarms
        )
        clear = vertical_clearance(r, climb, climb, dom.horizon)
    table_c = conflict(grid, dyn, r, horizon, sc.simulation.safety_preset)
    return SafetyTables(dom, table_c, dyn, vertical_clearance=clear)


def schedule(sc: Scenario) -> tuple[int, int, int]:
    """``(n_steps, record_every, metrics_every)`` in steps, from the scenario's times."""
    sim = sc.simulation
    n_steps = max(1, round(sim.duration / sim.dt))
    record_every = max(1, round(sim.record_interval / sim.dt))
    metrics_every = max(1, round((sim.metrics_interval or sim.dt) / sim.dt))
    return n_steps, record_every, metrics_every
