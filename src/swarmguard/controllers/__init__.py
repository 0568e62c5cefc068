"""Controllers other than the rules alone.

- ``mpc.py``: model-predictive baselines for simulation 3 (central and distributed, CasADi).
- ``heading.py``, ``orca.py``, ``mvp.py``, ``cbf.py``: the peer methods a user would pick instead
  (ORCA through RVO2, the modified voltage potential, a control-barrier-function filter), each a
  safety layer on the rules' command.
- ``select.py``: which controller a scenario's ``controller`` key names.

A controller is a stateful object with ``command(state, params, target, mates, threats)`` returning
a turn-rate override ``[N]`` [rad/s] (NaN: fly the rule command); ``simulate.step`` calls it once
per step when a scenario's ``controller`` is not ``"rules"``, and passes the rules' heading
deviation as ``nominal=`` to a controller whose ``uses_rules`` is true. A controller whose
``replaces_rules(state, params)`` is true flies every UAV in both rates (the learning
environments' hook when every UAV learns): the step then does not compute the rules' command.
"""

from .mpc import (
    CentralMPC,
    DistributedMPC,
    MPCController,
    MPCSettings,
    rollout,
)
from .select import CONTROLLERS, PEERS, from_scenario, make_controller

__all__ = [
    "CONTROLLERS",
    "PEERS",
    "CentralMPC",
    "DistributedMPC",
    "MPCController",
    "MPCSettings",
    "from_scenario",
    "make_controller",
    "rollout",
]
