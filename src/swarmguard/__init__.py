"""swarmguard: UAV-swarm flight and anticollision after Zhou, Li et al. (2022).

Public API::

    sc = load_scenario("single-swarm")       # validated scenario (TOML)
    state, params = build(sc)                # initial SwarmState and per-UAV FlightParams
    state = step(state, params)              # one pure step
    run = simulate(state, params, n_steps)   # many steps, recorded, with metrics
    df = load_run("results/crossing")        # a run folder as a pandas DataFrame
    ds = load_dataset("results/crossing")    # ... or an xarray Dataset (time x uav)
    set_threads(1)                           # kernels' threads (default: the usable cores)
"""

import logging as _logging

# first: it sets Numba's threading environment before anything imports Numba
from . import threads

# isort: split
from .data import load_dataset, load_metrics, load_run
from .neighbors import Neighbors, knn, knn_reference
from .params import FlightParams
from .rules import RULE_NAMES, RULES
from .scenario import Scenario, ScenarioError, build, builtin_scenarios, load_scenario
from .simulate import Run, simulate, step
from .state import SwarmState
from .threads import get_threads, set_threads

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
    "get_threads",
    "knn",
    "knn_reference",
    "load_dataset",
    "load_metrics",
    "load_run",
    "load_scenario",
    "set_threads",
    "simulate",
    "step",
    "threads",
]

__version__ = "0.1.0"

# library code logs through `logging` (the CLI prints); silent unless the application configures it
_logging.getLogger(__name__).addHandler(_logging.NullHandler())
