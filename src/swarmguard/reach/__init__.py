"""A small Hamilton–Jacobi–Isaacs reachability library (seed §3.3, §4.1–4.2).

Pure mathematics on grids: it knows nothing of swarms. ``safety/`` (the simulator's decision layer)
adapts it. The layout follows the hj_reachability pattern: a dynamics class declares its dynamics and
its control and disturbance bounds once. The solver derives the Hamiltonian and the optimal controls
from it. The numerical scheme is a setting, not a branch inside the solver.
"""

from .domain import (
    Domain,
    collision_region,
    conflict,
    safe_interval,
    unavoidable,
    victory_domain,
)
from .dynamics import ControlAffineDynamics
from .grid import Grid
from .interpolate import gradient, interpolate
from .solver import PRESETS, SolverSettings, backward_reachable_tube
from .systems import Air3D, straight_line_conflict

__all__ = [
    "PRESETS",
    "Air3D",
    "ControlAffineDynamics",
    "Domain",
    "Grid",
    "SolverSettings",
    "backward_reachable_tube",
    "collision_region",
    "conflict",
    "gradient",
    "interpolate",
    "safe_interval",
    "straight_line_conflict",
    "unavoidable",
    "victory_domain",
]
