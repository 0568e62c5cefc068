"""The scenario schema: every key a scenario file may hold, its type, bounds and default.

The records are frozen pydantic models; values a swarm leaves out come from the file's ``[defaults]``
table (see :mod:`.load`), then from the defaults below (their sources are given in docs/model.md).
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_serializer

from ..rules import RULE_NAMES

__all__ = [
    "ConflictsConfig",
    "DistancesConfig",
    "IntruderConfig",
    "MPCConfig",
    "MemberWeightsConfig",
    "OverallWeightsConfig",
    "PeersConfig",
    "Scenario",
    "ScenarioError",
    "SimulationConfig",
    "SwarmConfig",
    "UAVConfig",
    "WeightsConfig",
]


class ScenarioError(ValueError):
    """A scenario value is wrong: ``key`` (dotted path), the ``value`` given, what was ``expected``."""

    def __init__(self, key: str, value: Any, expected: str, source: str = "") -> None:
        self.key, self.value, self.expected, self.source = key, value, expected, source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{key}: expected {expected}, got {value!r}")


#: the world's size: a coordinate or length beyond this [m] is a mistake (10,000 km), a speed
#: beyond MAX_SPEED [m/s] too; weights beyond MAX_WEIGHT would swamp every other rule's to round-off
MAX_LENGTH = 1.0e7
MAX_SPEED = 1.0e4
MAX_WEIGHT = 1.0e6
MAX_ANGLE_DEG = 3600.0
#: a coordinate [m]
Coord = Annotated[float, Field(ge=-MAX_LENGTH, le=MAX_LENGTH)]
#: a point [x, y, z] in m
Vec3 = Annotated[list[Coord], Field(min_length=3, max_length=3)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class UAVConfig(_Model):
    """Airframe of one swarm's UAVs (seed 2.2). Units: m/s, 1/s, degrees, g, m."""

    speed: float = Field(20.0, gt=0, le=MAX_SPEED)
    k_psi: float = Field(1.0, gt=0)
    k_gamma: float = Field(1.0, gt=0)
    max_roll_deg: float = Field(60.0, gt=0, lt=90)
    load_factor_yaw: float = Field(3.0, gt=0)
    load_factor_pitch: float = Field(2.5, gt=1)
    min_turn_radius: float = Field(30.0, gt=0, le=MAX_LENGTH)
    max_path_angle_deg: float = Field(30.0, ge=0, lt=90)


class DistancesConfig(_Model):
    """Sensing and separation distances [m] (seed 2.2 and 3.2).

    Order required: detection > extended > evasion > min_interval > collision_radius, and
    min_interval <= expanded_interval < detection.
    """

    detection: float = Field(500.0, gt=0, le=MAX_LENGTH)
    extended: float = Field(300.0, gt=0, le=MAX_LENGTH)
    evasion: float = Field(150.0, gt=0, le=MAX_LENGTH)
    min_interval: float = Field(60.0, gt=0, le=MAX_LENGTH)
    expanded_interval: float = Field(120.0, gt=0, le=MAX_LENGTH)
    collision_radius: float = Field(5.0, gt=0, le=MAX_LENGTH)


class WeightsConfig(_Model):
    """Normal-flight rule weights (seed eqs 8–9), >= 0. One field per rule of ``rules.RULES``."""

    cohesion: float = Field(0.5, ge=0, le=MAX_WEIGHT)
    following: float = Field(0.25, ge=0, le=MAX_WEIGHT)
    homing: float = Field(1.0, ge=0, le=MAX_WEIGHT)
    dispersion: float = Field(10.0, ge=0, le=MAX_WEIGHT)
    alliance: float = Field(1.0, ge=0, le=MAX_WEIGHT)
    evasion: float = Field(0.0, ge=0, le=MAX_WEIGHT)


class OverallWeightsConfig(WeightsConfig):
    """Weights while the overall mechanism evades (§3.1): a large cohesion weight."""

    cohesion: float = Field(2.0, ge=0, le=MAX_WEIGHT)
    following: float = Field(0.0, ge=0, le=MAX_WEIGHT)
    homing: float = Field(0.5, ge=0, le=MAX_WEIGHT)
    dispersion: float = Field(10.0, ge=0, le=MAX_WEIGHT)
    alliance: float = Field(2.0, ge=0, le=MAX_WEIGHT)
    evasion: float = Field(20.0, ge=0, le=MAX_WEIGHT)


class MemberWeightsConfig(WeightsConfig):
    """Weights while the member mechanism evades (§3.2): cohesion reduced."""

    cohesion: float = Field(0.1, ge=0, le=MAX_WEIGHT)
    following: float = Field(0.0, ge=0, le=MAX_WEIGHT)
    homing: float = Field(1.0, ge=0, le=MAX_WEIGHT)
    dispersion: float = Field(10.0, ge=0, le=MAX_WEIGHT)
    alliance: float = Field(0.5, ge=0, le=MAX_WEIGHT)
    evasion: float = Field(20.0, ge=0, le=MAX_WEIGHT)


class SwarmConfig(_Model):
    """One swarm: size, initial scatter, route and its UAV/distance/weight tables."""

    name: str = "swarm"
    count: int = Field(10, ge=1)
    center: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 100.0])
    spread: float = Field(200.0, ge=0, le=MAX_LENGTH)
    heading_deg: float = Field(0.0, ge=-MAX_ANGLE_DEG, le=MAX_ANGLE_DEG)
    heading_spread_deg: float = Field(0.0, ge=0, le=180)
    waypoints: list[Vec3] = Field(default_factory=list)
    capture_radius: float = Field(100.0, gt=0, le=MAX_LENGTH)
    lookahead: float = Field(0.0, ge=0, le=MAX_LENGTH)
    rejoin_radius: float | None = Field(None, gt=0, le=MAX_LENGTH)
    hold: bool = False
    mechanism: Literal["none", "overall", "member"] = "none"
    safety: Literal["off", "filter"] = "off"
    uav: UAVConfig = UAVConfig()
    distances: DistancesConfig = DistancesConfig()
    weights: WeightsConfig = WeightsConfig()
    weights_overall: OverallWeightsConfig = OverallWeightsConfig()
    weights_member: MemberWeightsConfig = MemberWeightsConfig()


class IntruderConfig(_Model):
    """A non-cooperative UAV: obeys no rule. It flies a fixed track, a scripted turn, or a path of
    3-D waypoints (``intruders.py``).

    Without ``waypoints``, ``turn_rate_deg_s`` is the commanded rate inside ``[turn_start,
    turn_end)`` (straight and level outside it). With ``waypoints``, it steers toward each in turn,
    and ``turn_rate_deg_s`` (> 0) is its turn-rate bound, ``climb_rate_deg_s`` its path-angle-rate
    bound and ``max_path_angle_deg`` its path-angle bound; ``capture_radius`` (default: twice its
    turn radius V / turn rate, at least 50 m, so it never circles a waypoint) says when a waypoint
    is reached.
    """

    name: str = "intruder"
    start: Vec3
    heading_deg: float = Field(0.0, ge=-MAX_ANGLE_DEG, le=MAX_ANGLE_DEG)
    speed: float = Field(20.0, gt=0, le=MAX_SPEED)
    turn_rate_deg_s: float = Field(0.0, ge=-MAX_ANGLE_DEG, le=MAX_ANGLE_DEG)
    turn_start: float = Field(0.0, ge=0)
    turn_end: float | None = Field(None, ge=0)
    collision_radius: float = Field(5.0, gt=0, le=MAX_LENGTH)
    waypoints: list[Vec3] = Field(default_factory=list)
    climb_rate_deg_s: float = Field(5.0, gt=0)
    max_path_angle_deg: float = Field(20.0, ge=0, lt=90)
    capture_radius: float | None = Field(None, gt=0, le=MAX_LENGTH)

    @property
    def capture(self) -> float:
        """The capture radius in force [m] (see the class doc)."""
        if self.capture_radius is not None:
            return self.capture_radius
        rate = math.radians(abs(self.turn_rate_deg_s))
        return max(50.0, 2.0 * self.speed / rate) if rate > 0 else 50.0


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
    safety_margin: float = Field(2.0, ge=0, le=MAX_LENGTH)
    # the separation the HJI filter protects [m]: its tables are solved for this radius (then
    # inflated by safety_margin); None: the scenario's largest collision radius. Set it to the
    # NMAC threshold to promise no NMAC (docs/model.md §10)
    safety_radius: float | None = Field(None, gt=0, le=MAX_LENGTH)
    # 0: a table per airframe pair; w > 0: one conservative table per class of speeds of
    # relative width w (safety.tables.classed), so a world of many speeds solves few tables
    safety_speed_classes: float = Field(0.0, ge=0, le=1)
    # of a cooperative pair of unequal speeds, the slower leaves the pair to the faster while the
    # faster's own table shows it can keep clear (safety.stands_on, docs/model.md §10)
    safety_right_of_way: bool = True
    follow_redraw: float = Field(5.0, gt=0)


class MPCConfig(_Model):
    """Options of the model-predictive controllers (``controllers/mpc.py``, docs/model.md); the
    controllers take this record as it is (``controllers.MPCSettings`` is this class).

    Attributes:
        horizon: H, predicted MPC steps.
        step: T, length of one MPC step [s]; a whole multiple of the simulator's dt. The controller
            re-plans every T seconds.
        separation: minimum distance to mates and threats over the horizon [m], a soft constraint
            (its slack is penalised by ``w_slack``).
        max_neighbors: mates each UAV's distributed NLP plans against (nearest first).
        max_threats: threats (other swarms' UAVs, intruders) each UAV's constraints cover.
        w_homing, w_cohesion, w_dispersion, w_effort: cost weights (see ``controllers/mpc.py``).
        w_slack: exact-penalty weight of the separation constraints' slack.
        max_iter: IPOPT iteration limit (0 forces a failure: for tests).
        tol: IPOPT tolerance.
    """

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


class PeersConfig(_Model):
    """Options of the peer methods ``orca``, ``mvp`` and ``cbf`` (``controllers/orca.py``,
    ``mvp.py``, ``cbf.py``; docs/model.md, "Peer methods"). SI units.

    Attributes:
        separation: the distance each method keeps [m]: ORCA's two agent radii, MVP's protected
            zone radius, the CBF barrier's radius r.
        lookahead: ORCA's time horizon, MVP's conflict look-ahead and the CBF barrier's [s].
        mvp_margin: MVP's resolution factor on the protected zone (BlueSky's ``resofach``).
        cbf_alpha: the CBF's gain α [1/s]: the condition on the CPA barrier h is ḣ ≥ −α h (1/α
            is how fast a pair may approach conflict); the barrier's look-ahead is ``lookahead``.
        cbf_range: the CBF constrains the pairs closer than this [m]. Pairs farther than
            separation + lookahead × (the largest closing speed) cannot be in conflict within the
            look-ahead (340 m for 20 m/s UAVs and the defaults).
        cbf_slack_weight: the exact (linear) penalty on the slack of an urgent CBF condition
            [per rad/s]; above the QP's largest multiplier a slack is used only when the
            conditions cannot all be met.
    """

    separation: float = Field(20.0, gt=0, le=MAX_LENGTH)
    lookahead: float = Field(8.0, gt=0, le=1e4)
    mvp_margin: float = Field(1.05, ge=1.0, le=10.0)
    cbf_alpha: float = Field(1.0, gt=0, le=1e3)
    cbf_range: float = Field(400.0, gt=0, le=MAX_LENGTH)
    cbf_slack_weight: float = Field(10.0, gt=0)


class ConflictsConfig(_Model):
    """Thresholds of the conflict measures (``conflicts.py``; docs/model.md, "Conflict
    measures"): the separation minimum [m], the NMAC threshold [m], the detector's look-ahead [s]
    and the radius within which pairs of different groups have their CPA reported [m]."""

    separation: float = Field(20.0, gt=0, le=MAX_LENGTH)
    nmac: float = Field(10.0, gt=0, le=MAX_LENGTH)
    lookahead: float = Field(8.0, gt=0, le=1e4)
    encounter_radius: float = Field(150.0, gt=0, le=MAX_LENGTH)


class Scenario(_Model):
    """A whole scenario file, validated."""

    name: str = "scenario"
    description: str = ""
    #: who flies the swarms: the rules, a model-predictive baseline (seed §5.3), or a peer method
    #: on the rules' command (ORCA, MVP, a CBF filter)
    controller: Literal["rules", "mpc-central", "mpc-distributed", "orca", "mvp", "cbf"] = "rules"
    simulation: SimulationConfig = SimulationConfig()
    mpc: MPCConfig = MPCConfig()
    peers: PeersConfig = PeersConfig()
    conflicts: ConflictsConfig = ConflictsConfig()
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
        for key, default in (("peers", PeersConfig()), ("conflicts", ConflictsConfig())):
            if key in out and getattr(self, key) == default:
                out.pop(key)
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
