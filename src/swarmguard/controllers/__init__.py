"""Controllers other than the rules: model-predictive baselines for simulation 3 (``mpc.py``).

A controller is a stateful object with ``command(state, params, target, mates, threats)`` returning
a turn-rate override ``[N]`` [rad/s] (NaN: fly the rule command); ``simulate.step`` calls it once
per step when a scenario's ``controller`` is not ``"rules"``.
"""

from .mpc import (
    CONTROLLERS,
    CentralMPC,
    DistributedMPC,
    MPCController,
    MPCSettings,
    from_scenario,
    make_controller,
    rollout,
)

__all__ = [
    "CONTROLLERS",
    "CentralMPC",
    "DistributedMPC",
    "MPCController",
    "MPCSettings",
    "from_scenario",
    "make_controller",
    "rollout",
]
