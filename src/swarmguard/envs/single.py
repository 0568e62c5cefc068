"""A Gymnasium ``Env``: one learning UAV among rule-flying swarms and intruders.

Registered as ``swarmguard/Swarm-v0`` (``gymnasium.make("swarmguard/Swarm-v0",
scenario="intruder")``); ``gymnasium.make_vec("swarmguard/Swarm-v0", num_envs=8)`` gives the
vectorised form through Gymnasium's vector API. The action, observation and reward are those of
one agent of :class:`~swarmguard.envs.SwarmParallelEnv` (see ``envs.parallel``); every other UAV,
its own swarm's mates included, flies the rules. The episode terminates when the learner
collides or leaves the area, and is truncated after ``max_steps``.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..scenario import Scenario, load_scenario
from .reward import RewardWeights
from .world import SwarmWorld

__all__ = ["ENV_ID", "SwarmGymEnv"]

ENV_ID = "swarmguard/Swarm-v0"


class SwarmGymEnv(gym.Env):
    """One learning UAV of a scenario as a Gymnasium environment.

    Args:
        scenario: a built-in name, a TOML path, or a :class:`~swarmguard.scenario.Scenario`.
        learner: the learning UAV's index in the scenario's world (swarms in order; default 0,
            the first member of the first swarm).
        overrides, shield, action, reward, area_margin, max_steps: as for
            :class:`~swarmguard.envs.SwarmParallelEnv`.
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(
        self,
        scenario: str | Scenario = "intruder",
        learner: int = 0,
        *,
        overrides: dict | None = None,
        shield: bool = False,
        action: str = "rates",
        reward: RewardWeights | None = None,
        area_margin: float = 1000.0,
        max_steps: int | None = None,
        render_mode: str | None = None,
    ):
        if render_mode is not None:
            raise ValueError(
                f"render_mode: expected None (use `swarmguard animate`), got {render_mode!r}"
            )
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, overrides)

        def pick(state, params):
            if not (isinstance(learner, int | np.integer) and 0 <= learner < state.n):
                raise ValueError(
                    f"learner: expected a UAV index in [0, {state.n}), got {learner!r}"
                )
            mask = np.zeros(state.n, bool)
            mask[learner] = True
            return mask

        self.world = SwarmWorld(
            sc, pick, shield=shield, action=action, reward=reward, area_margin=area_margin,
            max_steps=max_steps,
        )  # fmt: skip
        self.render_mode = None
        self.observation_space = spaces.Box(*self.world.layout.bounds(), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    @property
    def layout(self):
        """Where each part lies in an observation (``envs.observe.Layout``)."""
        return self.world.layout

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``seed`` picks the world (the scenario with ``simulation.seed``
        replaced), so the same seed gives the same episode."""
        super().reset(seed=seed)
        if seed is not None:
            world_seed = int(seed)
        elif getattr(self, "_started", False):
            world_seed = int(self.np_random.integers(2**31))
        else:
            world_seed = None
        self._started = True
        _, obs = self.world.reset(world_seed)
        return obs[0], {}

    def step(self, action):
        if self.world.agents.size == 0:
            raise RuntimeError("the episode is over: call reset()")
        r = self.world.step(np.asarray(action, dtype=float).reshape(1, 2))
        info = {
            "shield": bool(r.shield[0]),
            "safety_class": int(r.safety_class[0]),
            "collided": bool(r.collided[0]),
            "left_area": bool(r.left_area[0]),
        }
        return r.obs[0], float(r.reward[0]), bool(r.terminated[0]), bool(r.truncated[0]), info

    def rule_action(self, filtered: bool = False) -> np.ndarray:
        """The baseline policies: the action that flies the learner as the rules would
        (``filtered``: the rules through the HJI safety filter)."""
        return self.world.rule_actions(filtered)[0].astype(np.float32)
