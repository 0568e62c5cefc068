"""A PettingZoo ``ParallelEnv``: every UAV of the learning swarms is an agent.

Agents are named ``uav_<i>``, ``i`` the UAV's index in the scenario's world (swarms in order, then
intruders). Each agent's action is a ``Box(-1, 1, (2,))``: its commanded heading and path-angle
rates as fractions of its manoeuvre limits (``action="rates"``), or its desired heading (x pi) and
path angle (x gamma_max) (``action="angles"``; the rules' gains turn them into rates). Each
observation is a flat ``Box`` of ``envs.observe.Layout.size`` float32 values (own state, k nearest
mates and threats in the UAV's own frame, padded, with masks). The rewards' terms and weights are
in ``envs.reward``.

An agent that collides or leaves the area terminates: that step returns its last observation,
reward and ``terminated = True``, and it is gone from :attr:`agents` from then on (PettingZoo's
agent death). The episode is truncated for everyone after ``max_steps``.

The baselines, :meth:`SwarmParallelEnv.rule_actions` (the rule controller) and its ``filtered``
form (the rules through the HJI safety filter), return the actions that fly the agents as the
simulator's own decision layer would. With ``shield=True`` the filter also guards the learner's
actions; ``infos[agent]["shield"]`` says whether it changed them.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import repeat
from typing import ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..scenario import Scenario
from .reward import RewardWeights
from .world import SwarmWorld

__all__ = ["SwarmParallelEnv"]

#: the shield's safety classes (0 free, 1 conflict, 2 emergency)
_CLASSES = 3
#: the info of an agent for each (shield acted, safety class), index ``shield * 3 + class``;
#: every step hands out copies, never these
_INFOS = np.empty(2 * _CLASSES, dtype=object)
for _i in range(2 * _CLASSES):
    _INFOS[_i] = {"shield": bool(_i // _CLASSES), "safety_class": _i % _CLASSES}


def _learning_swarms(sc: Scenario, swarms: Sequence[int | str] | None):
    names = [s.name for s in sc.swarms]
    if swarms is None:
        return list(range(len(names)))
    out = []
    for s in swarms:
        if isinstance(s, str) and s in names:
            out.append(names.index(s))
        elif isinstance(s, int | np.integer) and 0 <= int(s) < len(names):
            out.append(int(s))
        else:
            raise ValueError(
                f"learners: expected swarm names {names} or indices below {len(names)}, got {s!r}"
            )
    return out


class SwarmParallelEnv(ParallelEnv):
    """The learning swarms of a scenario as a PettingZoo parallel environment.

    Args:
        scenario: a built-in name, a TOML path, or a :class:`~swarmguard.scenario.Scenario`.
        learners: the learning swarms, by name or index (default: every swarm; intruders never
            learn).
        overrides: dotted scenario overrides, e.g. ``{"simulation.seed": 3}``.
        shield: guard the agents' heading rates with the HJI safety filter.
        action: ``"rates"`` or ``"angles"`` (see the module docstring).
        reward: the reward's weights (``envs.reward.RewardWeights``).
        area_margin: how far beyond the box of the start and the waypoints [m] an agent may fly.
        max_steps: steps per episode (default: the scenario's duration / dt).
    """

    metadata: ClassVar[dict] = {
        "name": "swarmguard_swarm_v0",
        "render_modes": [],
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | Scenario = "crossing",
        learners: Sequence[int | str] | None = None,
        *,
        overrides: dict | None = None,
        shield: bool = False,
        action: str = "rates",
        reward: RewardWeights | None = None,
        area_margin: float = 1000.0,
        max_steps: int | None = None,
    ):
        from ..scenario import load_scenario

        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, overrides)
        ids = _learning_swarms(sc, learners)
        self.world = SwarmWorld(
            sc,
            lambda state, params: np.isin(state.swarm, ids) & ~params.scripted,
            shield=shield,
            action=action,
            reward=reward,
            area_margin=area_margin,
            max_steps=max_steps,
        )
        self.render_mode = None
        self.uav_ids = np.flatnonzero(self.world.learner)
        self.possible_agents = [f"uav_{i}" for i in self.uav_ids]
        self.agents: list[str] = []
        self.observation_spaces = {
            a: spaces.Box(*self.world.layout.bounds(), dtype=np.float32)
            for a in self.possible_agents
        }
        self.action_spaces = {
            a: spaces.Box(-1.0, 1.0, (2,), np.float32) for a in self.possible_agents
        }
        self._rng = np.random.default_rng()
        self._names: list[str] = []  # the agents _all_false is for
        self._all_false: dict[str, bool] = {}

    @property
    def layout(self):
        """Where each part lies in an observation (``envs.observe.Layout``)."""
        return self.world.layout

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``seed`` picks the world (the scenario's seed with ``simulation.seed``
        replaced): the same seed gives the same episode. None: the scenario's own seed the first
        time, then a seed drawn from the last one."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            world_seed = int(seed)
        elif not hasattr(self, "_episodes"):
            world_seed = None
        else:
            world_seed = int(self._rng.integers(2**31))
        self._episodes = getattr(self, "_episodes", 0) + 1
        agents, obs = self.world.reset(world_seed)
        names = self.possible_agents
        self.agents = [names[a] for a in agents]
        return dict(zip(self.agents, obs, strict=True)), {a: {} for a in self.agents}

    def _actions(self, actions: dict) -> np.ndarray:
        if len(actions) == len(self.agents) and list(actions) == self.agents:
            # the usual call: one action per live agent, in order (one array operation)
            # concatenated as they come, then cast once (casting per input array is slower)
            flat = np.concatenate(list(actions.values()))
            if flat.shape == (2 * len(self.agents),):
                return flat.astype(float)
        index = {a: i for i, a in enumerate(self.agents)}
        out = np.zeros((len(self.agents), 2))
        for a, v in actions.items():
            if a in index:
                out[index[a]] = np.asarray(v, float).reshape(2)
        return out

    def _keyed(self, names: list[str], values) -> dict:
        """``dict(zip(names, values))``, filled into a copy of the cached dict of ``names`` (no
        growing and rehashing of a new dict)."""
        out = self._all_false.copy()
        out.update(zip(names, values, strict=True))
        return out

    def _flags(self, names: list[str], flags: np.ndarray) -> dict[str, bool]:
        """``{agent: bool}`` from ``[B]`` flags, as a copy of the cached all-False dict of
        ``names`` with the (few) True entries set."""
        if flags.all():
            return dict.fromkeys(names, True)
        out = self._all_false.copy()
        if not flags.any():
            return out
        for k in np.flatnonzero(flags).tolist():
            out[names[k]] = True
        return out

    def _infos(self, names: list[str], result) -> dict[str, dict]:
        """One fresh ``{"shield", "safety_class"}`` dict per agent (copies of the few possible
        ones, no per-agent Python code), ``collided`` and ``left_area`` added for the
        terminated."""
        shield, cls = result.shield, result.safety_class
        if not (shield.any() or cls.any()):
            per_agent = map(dict.copy, repeat(_INFOS[0], len(names)))
        elif cls.min() >= 0 and cls.max() < _CLASSES:
            codes = shield.astype(np.int8) * np.int8(_CLASSES) + cls.astype(np.int8)
            per_agent = map(dict.copy, _INFOS[codes].tolist())
        else:  # a class without a template (not one the filter reports)
            per_agent = (
                {"shield": s, "safety_class": c}
                for s, c in zip(shield.tolist(), cls.tolist(), strict=True)
            )
        infos = self._keyed(names, per_agent)
        for k in np.flatnonzero(result.terminated).tolist():  # why they terminated
            infos[names[k]]["collided"] = bool(result.collided[k])
            infos[names[k]]["left_area"] = bool(result.left_area[k])
        return infos

    def step(self, actions: dict):
        """One step of every live agent (a missing action flies straight: rates 0).

        The returned dicts are built from the world's ``[B]`` arrays without per-agent Python
        code: each observation is a row (a view) of the step's ``[B, size]`` observation array,
        which is allocated afresh every step and never written by the env again, so an
        observation kept from an earlier step keeps its values; each agent gets its own
        info dict."""
        names = self.agents
        result = self.world.step(self._actions(actions).reshape(-1, 2))
        if self.world.agents.size != len(names):  # some agents died (or the episode ended)
            # indices as Python ints first: indexing a list with NumPy ints costs ~0.5 µs each
            self.agents = list(map(self.possible_agents.__getitem__, self.world.agents.tolist()))
        if self._names is not names or len(self._all_false) != len(names):
            # agents died or a new episode (reset and step make a new list whenever the agents
            # change): one dict.fromkeys per change, an O(1) test otherwise
            self._names = names
            self._all_false = dict.fromkeys(names, False)
        return (
            self._keyed(names, result.obs),
            self._keyed(names, result.reward.tolist()),
            self._flags(names, result.terminated),
            self._flags(names, result.truncated),
            self._infos(names, result),
        )

    def rule_actions(self, filtered: bool = False) -> dict[str, np.ndarray]:
        """The baseline policies: each live agent's action that flies it as the rules would
        (``filtered``: the rules through the HJI safety filter)."""
        a = self.world.rule_actions(filtered).astype(np.float32)
        return dict(zip(self.agents, a, strict=True))

    def close(self):
        pass
