"""The batched world behind both environments: the simulator's own step for every UAV at once,
with the learning UAVs' commands, an optional safety shield, observations, rewards and the end
of an agent's flight, all as ``[B, ...]`` array operations (no per-agent Python loop).

One :meth:`SwarmWorld.step` is one :func:`swarmguard.step` of the whole world. The learners' turn
and path-angle rates enter through the step's ``controller`` hook, which also hands back the
picture the step sensed (mates, threats, route targets), so observing costs no second
neighbour search: an observation shows the neighbours sensed at the start of the step, at their
positions after it. The route computed after the step for the observations is handed to the next
step (``step(..., routed=...)``), so it is not computed twice; the contacts, the area exit and the
reward are one compiled pass (``envs.outcome``).

**Shield.** With ``shield=True`` the learners' heading-rate commands go through the HJI safety
filter (``safety.filter.filter_commands``, the decision layer of ``safety = "filter"``) on the
same sensed pairs before the world moves; the step reports which commands it changed. The pair
tables are those the scenario would need if the learners' swarms flew ``safety = "filter"``
(solved once and cached in ``$SWARMGUARD_CACHE``).

**Agent death.** A UAV that collides (another UAV within the pair's collision radius, the larger
of the two, after the step) leaves the world, learner or not; a learner that leaves the area (the
box around the starting positions and all waypoints, grown by ``area_margin``) leaves it too. The
arrays are then cut to the UAVs still flying, so the next step never simulates a dead UAV.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from .._jit import jit
from ..kinematics import wrap_angle
from ..neighbors import SAME, Neighbors, knn, mates_and_threats
from ..params import FlightParams
from ..safety.filter import filter_commands
from ..safety.tables import table_set
from ..scenario import Scenario, build, load_scenario, schedule
from ..scenario.world import table_specs
from ..simulate import step
from ..state import SwarmState
from ..waypoints import route
from .observe import Layout, observe
from .outcome import outcome, weight_vector
from .reward import RewardWeights

__all__ = ["ACTIONS", "StepResult", "SwarmWorld"]

log = logging.getLogger(__name__)

#: what an action in [-1, 1]^2 means: "rates", the commanded heading and path-angle rates as
#: fractions of the UAV's manoeuvre limits; "angles", the desired heading (x pi) and path angle
#: (x gamma_max), flown with the rules' own proportional gains (seed eqs 6-7)
ACTIONS = ("rates", "angles")
_BUILD_CACHE = 8  # worlds kept per environment, by seed (a reset with a known seed builds nothing)


@dataclass(frozen=True, eq=False)
class StepResult:
    """What one step did to the learners that flew it, ``[B]`` rows in the order of ``agents``.

    Attributes:
        agents: agent indices (into the environment's ``possible_agents``).
        obs: ``[B, layout.size]`` float32 observations after the step.
        reward: ``[B]`` rewards; terms as in ``envs.reward``.
        terminated: ``[B]`` the agent collided or left the area; truncated: ``[B]`` the episode's
            step limit was reached.
        shield: ``[B]`` the shield changed the agent's heading-rate command (False without one).
        safety_class: ``[B]`` int8 the shield's class of the agent (0 free, 1 conflict,
            2 emergency; 0 without a shield).
        collided, left_area: ``[B]`` why an agent terminated.
        progress, spacing: ``[B]`` the reward's first two terms, unweighted.
    """

    agents: np.ndarray
    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    shield: np.ndarray
    safety_class: np.ndarray
    collided: np.ndarray
    left_area: np.ndarray
    progress: np.ndarray
    spacing: np.ndarray


def sense(state: SwarmState, params: FlightParams) -> tuple[Neighbors, Neighbors]:
    """The mates and threats the simulator's step would sense in ``state``."""
    if params.n_swarms > 1:
        return mates_and_threats(state.pos, state.swarm, params.detection, params.max_neighbors)
    mates = knn(state.pos, state.swarm, params.detection, params.max_neighbors, SAME)
    none = Neighbors(
        np.full((state.n, 1), -1, np.int64),
        np.full((state.n, 1), np.inf),
        np.zeros(state.n, np.int64),
    )
    return mates, none


@jit
def _scaled_rates(actions, rows, psi_rate_max, gamma_rate_max, rp, rg):
    """``rp, rg`` ``[B]``: the actions ``[B, 2]`` clipped to [-1, 1] (a NaN: 0, straight) times
    the learners' (``rows``) rate limits; the same bits as ``np.clip`` then the product."""
    for b in range(rows.shape[0]):
        i = rows[b]
        for q in range(2):
            v = actions[b, q]
            if math.isnan(v):
                v = 0.0
            elif v > 1.0:
                v = 1.0
            elif v < -1.0:
                v = -1.0
            if q == 0:
                rp[b] = v * psi_rate_max[i]
            else:
                rg[b] = v * gamma_rate_max[i]


def take(state: SwarmState, params: FlightParams, keep: np.ndarray):
    """The world cut to the UAVs ``keep`` ``[N]`` (bool): every per-UAV array indexed, the
    following rule's partners renumbered (-1 where the partner left)."""
    n = state.n
    new_index = np.cumsum(keep) - 1
    p = state.partner
    valid = p >= 0
    partner = np.full(n, -1, np.int64)
    partner[valid] = np.where(keep[p[valid]], new_index[p[valid]], -1)
    fields = {}
    for f in dataclasses.fields(SwarmState):
        v = getattr(state, f.name)
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == n:
            fields[f.name] = v[keep]
    fields["partner"] = partner[keep]
    changes = {}
    for f in dataclasses.fields(FlightParams):
        v = getattr(params, f.name)
        if f.name != "waypoints" and isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == n:
            changes[f.name] = v[keep]
    if params.safety_tables is not None and not changes["safety_on"].any():
        changes["safety_tables"] = None
    return state.evolve(**fields), params.evolve(**changes)


class _Learners:
    """The step's controller: the learners' rates replace the rule command (NaN elsewhere), through
    the shield when there is one; keeps what the step sensed for the observations."""

    def __init__(self, world: SwarmWorld):
        self.world = world
        self.sensed = None
        self.shield = self.safety_class = None

    def replaces_rules(self, state, params) -> bool:
        """Every UAV learns: the step need not compute the rules' command (nothing reads it)."""
        return self.world.rows.size == state.n

    def command(self, state, params, target, mates, threats):
        w = self.world
        rows = w.rows
        rp_cmd, rg_cmd = w.commanded_rates(state, params, w.pending)
        n = state.n
        if rows.size == n:  # every UAV learns: the commands are the whole override
            rp, rg = rp_cmd, rg_cmd
        else:
            rp, rg = np.full(n, np.nan), np.full(n, np.nan)
            rp[rows], rg[rows] = rp_cmd, rg_cmd
        self.shield = np.zeros(rows.size, bool)
        self.safety_class = np.zeros(rows.size, np.int8)
        if w.shield and rows.size:
            on = np.zeros(n, bool)
            on[rows] = True
            filtered, cls, _ = filter_commands(
                w.tables, state.pos, state.psi, mates.idx, threats.idx, on, np.ones(n),
                np.where(on, rp, 0.0), params.psi_rate_max, params.dt, params.safety_airframe,
                speed=state.speed if params.planar else state.speed * np.cos(state.gamma),
            )  # fmt: skip
            self.shield = np.abs(filtered[rows] - rp_cmd) > 1e-9
            self.safety_class = cls[rows]
            rp[rows] = filtered[rows]
        self.sensed = (mates, threats, target)
        return rp, rg


class SwarmWorld:
    """A scenario's world with some UAVs flown by actions (the learners) and the rest by the rules.

    Args:
        scenario: a built-in name, a TOML path or a :class:`~swarmguard.scenario.Scenario`.
        learners: ``[N]`` bool over the scenario's UAVs (swarms first, then intruders), or a
            function of the initial :class:`SwarmState` and :class:`FlightParams` returning it;
            intruders cannot learn.
        overrides: dotted scenario overrides (``load_scenario``), for names and paths.
        shield: filter the learners' heading rates through the HJI safety filter.
        action: one of :data:`ACTIONS`.
        reward: the reward's weights.
        area_margin: how far [m] beyond the box of the starting positions and waypoints a
            learner may fly before it leaves the area.
        max_steps: steps per episode (default: the scenario's duration / dt).
    """

    def __init__(
        self,
        scenario: str | Scenario,
        learners,
        *,
        overrides: dict | None = None,
        shield: bool = False,
        action: str = "rates",
        reward: RewardWeights | None = None,
        area_margin: float = 1000.0,
        max_steps: int | None = None,
    ):
        if action not in ACTIONS:
            raise ValueError(f"action: expected one of {ACTIONS}, got {action!r}")
        if not (math.isfinite(area_margin) and area_margin >= 0):
            raise ValueError(f"area_margin: expected a finite distance >= 0 [m], got {area_margin}")
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, overrides)
        self.scenario = sc
        self.shield, self.action = bool(shield), action
        self.reward_weights = reward if reward is not None else RewardWeights()
        self._weights = weight_vector(self.reward_weights)
        state, params = build(sc)
        mask = learners(state, params) if callable(learners) else learners
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (state.n,):
            raise ValueError(f"learners: expected {state.n} flags (one per UAV), got {mask.shape}")
        if (mask & params.scripted).any():
            raise ValueError("learners: an intruder cannot learn (it flies its script)")
        if not mask.any():
            raise ValueError("learners: expected at least one learning UAV, got none")
        self.learner = mask
        self.learner_swarm = state.swarm[mask]
        n_steps = schedule(sc)[0]
        self.max_steps = int(max_steps) if max_steps is not None else n_steps
        if self.max_steps < 1:
            raise ValueError(f"max_steps: expected >= 1, got {max_steps}")
        pts = np.concatenate([state.pos, params.waypoints.reshape(-1, 3)])
        self.area = (pts.min(axis=0) - area_margin, pts.max(axis=0) + area_margin)
        k = params.max_neighbors
        self.layout = Layout(k_mates=k, k_threats=k if params.n_swarms > 1 else 0)
        self._tables = None
        self._worlds: OrderedDict[int, tuple[SwarmState, FlightParams]] = OrderedDict()
        self._worlds[sc.simulation.seed] = self._prepare(state, params)
        self._controller = _Learners(self)
        self._peek_params: tuple | None = None
        self.state: SwarmState | None = None
        # (state, params, (waypoint, target)): the route of the state, for the next step
        self._routed: tuple | None = None

    # -- the world -------------------------------------------------------------------------
    @property
    def tables(self):
        """The pair tables for the learners as if their swarms filtered (solved or loaded once)."""
        if self._tables is None:
            swarms = set(self.learner_swarm.tolist())
            sc = self.scenario
            filtering = [
                s.model_copy(update={"safety": "filter"}) if i in swarms else s
                for i, s in enumerate(sc.swarms)
            ]
            specs, labels = table_specs(sc.model_copy(update={"swarms": filtering}))
            log.info("safety tables for the learners: %d pair specs", len(specs))
            self._tables = table_set(specs, len(labels), tuple(labels))
        return self._tables

    def _prepare(self, state, params):
        """The learners fly their actions, not the rules' filter: their ``safety_on`` is off."""
        on = params.safety_on & ~self.learner
        changes = {"safety_on": on}
        if not on.any():
            changes["safety_tables"] = None
        return state, params.evolve(**changes)

    def _world(self, seed: int):
        if seed in self._worlds:
            self._worlds.move_to_end(seed)
            return self._worlds[seed]
        sim = self.scenario.simulation.model_copy(update={"seed": int(seed)})
        world = self._prepare(*build(self.scenario.model_copy(update={"simulation": sim})))
        self._worlds[seed] = world
        if len(self._worlds) > _BUILD_CACHE:
            self._worlds.popitem(last=False)
        return world

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Start an episode from the world of ``seed`` (None: the scenario's seed); returns the
        agents ``[A]`` and their observations ``[A, size]``."""
        seed = self.scenario.simulation.seed if seed is None else int(seed)
        self.state, self.params = self._world(seed)
        if self.shield:
            self.tables  # noqa: B018 -- solved or loaded now, not inside the first step
        self._set_rows(np.flatnonzero(self.learner))
        self.agents = np.arange(self.rows.size)
        self.steps = 0
        self.pending = np.zeros((self.rows.size, 2))
        mates, threats = sense(self.state, self.params)
        wp_target = route(
            self.state.pos, self.state.swarm, self.state.waypoint, self.params.waypoints,
            self.params.waypoint_first, self.params.waypoint_last, self.params.route_origin,
            self.params.lookahead, self.params.capture_radius, self.params.n_swarms,
            self.params.route_hold, self.params.rejoin,
        )  # fmt: skip
        self._routed = (self.state, self.params, wp_target)  # the first step's route too
        obs = self._observe(self.state, wp_target[1], mates.idx, threats.idx)
        return self.agents, obs

    def _set_rows(self, rows: np.ndarray) -> None:
        """The learners' rows ``[B]`` in the world's arrays, and their inverse ``[N]`` (-1: the
        UAV flies the rules), which the step's one-pass kernel reads."""
        self.rows = rows
        self._row_of = np.full(self.state.n, -1, np.int64)
        self._row_of[rows] = np.arange(rows.size)

    def _observe(self, state, target, mates, threats):
        s = state
        return observe(
            self.layout, s.pos, s.psi, s.gamma, self.params.detection, target, self.rows,
            mates[self.selection], threats[self.selection],
        )  # fmt: skip

    @property
    def selection(self):
        """Index the world's ``[N]`` arrays with this for the learners' ``[B]`` rows:
        :attr:`rows`, or ``slice(None)`` when every UAV of the world learns (a view, not a
        gather; the rows are sorted, so B = N means all of them in order)."""
        return slice(None) if self.rows.size == self.state.n else self.rows

    def commanded_rates(self, state, params, actions):
        """The learners' commanded (heading, path-angle) rates ``[B]`` [rad/s] from their actions
        ``[B, 2]`` in [-1, 1], within the manoeuvre limits."""
        if self.action == "rates":  # one compiled pass (it was seven NumPy calls)
            rp, rg = np.empty(actions.shape[0]), np.empty(actions.shape[0])
            _scaled_rates(actions, self.rows, params.psi_rate_max, params.gamma_rate_max, rp, rg)
            return rp, rg
        rows = self.selection
        a = np.clip(actions, -1.0, 1.0)  # +-inf to +-1; a NaN (the clip keeps it) flies straight
        nan = np.isnan(a)
        if nan.any():
            a[nan] = 0.0
        pmax, gmax = params.psi_rate_max[rows], params.gamma_rate_max[rows]
        rp = params.k_psi[rows] * wrap_angle(a[:, 0] * math.pi - state.psi[rows])
        rg = params.k_gamma[rows] * (a[:, 1] * params.gamma_max[rows] - state.gamma[rows])
        return np.clip(rp, -pmax, pmax), np.clip(rg, -gmax, gmax)

    def step(self, actions: np.ndarray) -> StepResult:
        """Fly one step with the learners' ``actions`` ``[B, 2]`` (rows in the order of
        :attr:`agents`); the dead leave the world afterwards."""
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions, dtype=float)
        if actions.shape != (self.rows.size, 2):
            raise ValueError(f"actions: expected shape ({self.rows.size}, 2), got {actions.shape}")
        self.pending = actions
        s0, params, rows = self.state, self.params, self.rows
        # the route of s0 was computed for the last step's observations (or the reset's); not
        # after UAVs left the world (a swarm's capture depends on its members), nor if the state
        # or the params were replaced from outside since
        routed = self._routed
        if routed is not None and (routed[0] is not s0 or routed[1] is not params):
            routed = None
        s1 = step(
            s0, params, controller=self._controller, routed=None if routed is None else routed[2]
        )
        mates, threats, _ = self._controller.sensed
        shield, cls = self._controller.shield, self._controller.safety_class
        wp_target = route(
            s1.pos, s1.swarm, s1.waypoint, params.waypoints, params.waypoint_first,
            params.waypoint_last, params.route_origin, params.lookahead, params.capture_radius,
            params.n_swarms, params.route_hold, params.rejoin,
        )  # fmt: skip
        self._routed = (s1, params, wp_target)
        target = wp_target[1]
        out = outcome(
            self.layout, self._weights, s0.pos, s1, params, target, rows, self._row_of,
            mates.idx, threats.idx, self.area, shield,
        )  # fmt: skip
        self.steps += 1
        terminated = out.collided | out.left_area
        truncated = np.full(rows.size, self.steps >= self.max_steps)
        result = StepResult(
            self.agents, out.obs, out.reward, terminated, truncated, shield, cls, out.collided,
            out.left_area, out.progress, out.spacing,
        )  # fmt: skip
        self.state = s1
        if out.dead.any():
            keep = ~out.dead
            self.state, self.params = take(s1, params, keep)
            self._routed = None
            self.agents = self.agents[keep[rows]]
            learner = np.zeros(s1.n, bool)
            learner[rows] = True
            self._set_rows(np.flatnonzero(learner[keep]))
            log.debug("step %d: %d UAVs left the world", self.steps, int(out.dead.sum()))
        if truncated.any():
            self.agents = self.agents[:0]
            self._set_rows(self.rows[:0])
        return result

    def rule_actions(self, filtered: bool = False) -> np.ndarray:
        """The actions ``[B, 2]`` that would have the learners fly as the rules command them now
        (``filtered``: the rules through the HJI safety filter, ``safety = "filter"``): the
        baseline policies. One extra step of the world is computed and thrown away."""
        if self.state is None:
            raise RuntimeError("call reset() before asking for the rule actions")
        s, p = self.state, self.params
        if filtered:
            if self._peek_params is None or self._peek_params[0] is not p:
                on = p.safety_on.copy()
                on[self.rows] = True
                self._peek_params = (p, p.evolve(safety_on=on, safety_tables=self.tables))
            p = self._peek_params[1]
        peek = step(s, p)
        rows = self.rows
        rp = wrap_angle(peek.psi[rows] - s.psi[rows]) / p.dt
        rg = (peek.gamma[rows] - s.gamma[rows]) / p.dt
        if self.action == "rates":
            pmax, gmax = p.psi_rate_max[rows], p.gamma_rate_max[rows]
            a = np.stack([rp / pmax, np.where(gmax > 0, rg / np.where(gmax > 0, gmax, 1), 0)], 1)
        else:
            psi_d = wrap_angle(s.psi[rows] + rp / p.k_psi[rows])
            gamma_d = s.gamma[rows] + rg / p.k_gamma[rows]
            top = p.gamma_max[rows]
            a = np.stack(
                [psi_d / math.pi, np.where(top > 0, gamma_d / np.where(top > 0, top, 1), 0)], 1
            )
        return np.clip(a, -1.0, 1.0)
