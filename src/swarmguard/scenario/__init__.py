"""Scenarios: TOML files -> validated records -> initial state and per-UAV parameters.

A scenario is a TOML file (built-ins ship in ``swarmguard/scenarios/``). It is validated as a whole
before anything runs: an unknown key, a wrong type, a non-positive speed or distance, distances out of
order, a negative weight, NaN, or N < 1 raise :class:`ScenarioError` naming the key, the value and what
was expected.

- ``schema.py``: the records (every key, its type, bounds and default);
- ``load.py``: find, parse, override, merge defaults, validate, check relations;
- ``world.py``: the initial state and parameters, and which safety tables the run needs.
"""

from .load import builtin_scenarios, load_scenario, parse_scenario
from .schema import (
    DistancesConfig,
    IntruderConfig,
    MPCConfig,
    Scenario,
    ScenarioError,
    SimulationConfig,
    SwarmConfig,
    UAVConfig,
    WeightsConfig,
)
from .world import airframe_turn_rate, build, schedule, table_spec

__all__ = [
    "DistancesConfig",
    "IntruderConfig",
    "MPCConfig",
    "Scenario",
    "ScenarioError",
    "SimulationConfig",
    "SwarmConfig",
    "UAVConfig",
    "WeightsConfig",
    "airframe_turn_rate",
    "build",
    "builtin_scenarios",
    "load_scenario",
    "parse_scenario",
    "schedule",
    "table_spec",
]
