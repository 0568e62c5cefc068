"""Learning environments on the batched simulator: a PettingZoo ``ParallelEnv`` for the learning
swarms (``parallel.py``), a Gymnasium ``Env`` for one learning UAV (``single.py``, registered as
``swarmguard/Swarm-v0``), the world both step (``world.py``), what an agent observes
(``observe.py``), its reward (``reward.py``) and what one step did, in one compiled pass
(``outcome.py``)."""

import gymnasium

from .observe import NEIGHBOR_FEATURES, OWN_FEATURES, Layout
from .parallel import SwarmParallelEnv
from .reward import RewardWeights
from .single import ENV_ID, SwarmGymEnv
from .world import ACTIONS, StepResult, SwarmWorld

__all__ = [
    "ACTIONS",
    "ENV_ID",
    "NEIGHBOR_FEATURES",
    "OWN_FEATURES",
    "Layout",
    "RewardWeights",
    "StepResult",
    "SwarmGymEnv",
    "SwarmParallelEnv",
    "SwarmWorld",
]

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="swarmguard.envs.single:SwarmGymEnv")
