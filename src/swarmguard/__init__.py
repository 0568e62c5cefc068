"""swarmguard: UAV-swarm flight and anticollision after Zhou, Li et al. (2022).

Public API::

    sc = load_scenario("single-swarm")       # validated scenario (TOML)
    state, params = build(sc)                # initial SwarmState and per-UAV FlightParams
    state = step(state, params)              # one pure step
    run = simulate(state, params, n_steps)   # many steps, recorded, with metrics
"""

from .neighbors import Neighbors, knn, knn_reference
from .params import FlightParams
from .rules import RULE_NAMES, RULES
from .scenario import Scenario, ScenarioError, build, builtin_scenarios, load_scenario
from .simulate import Run, simulate, step
from .state import SwarmState

__all__ = [
    "RULES",
    "RULE_NAMES",
    "FlightParams",
    "Neighbors",
    "Run",
    "Scenario",
    "ScenarioError",
    "SwarmState",
    "build",
    "builtin_scenarios",
    "knn",
    "knn_reference",
    "load_scenario",
    "simulate",
    "step",
]

__version__ = "0.1.0"
