"""What a flight rule is: ``(Sense) -> RuleOutput`` (desired angles and an activity mask).

A rule turns what each UAV senses into the track angles it would like to fly (seed eqs 10–27) and says
whether it has anything to act on. Each rule module holds the compiled function and its NumPy twin
(``reference``) used by the tests as an oracle; ``rules/__init__.py`` lists the rules in a table the
simulator composes, so adding a rule is one new module plus one line in that table.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._jit import jit
from ..neighbors import Neighbors

__all__ = ["Rule", "RuleOutput", "Sense", "angles_of", "angles_of_reference"]


@dataclass(eq=False, slots=True)
class Sense:
    """What every UAV perceives at one step (the rules' only input; rules only read it).

    Attributes:
        pos: ``[N, 3]`` positions [m].
        vel: ``[N, 3]`` unit flight directions (eqs 1–3 with V = 1).
        psi, gamma: ``[N]`` current track angles [rad].
        swarm: ``[N]`` swarm id.
        mates: the k nearest members of the same swarm within the detection distance.
        target: ``[N, 3]`` current homing target; rows of NaN where the swarm has none.
        partner: ``[N]`` the randomly drawn member to follow, -1 if none.
        min_interval: ``[N]`` the dispersion distance [m] in force (mechanisms may widen it).
        collision_radius: ``[N]`` [m].
        speed: ``[N]`` flight speeds [m/s].
        threats: the k nearest UAVs of *other* swarms (and intruders) within the detection distance.
        common: ``[N]`` bool, evade on the swarm's common picture (overall mechanism).
        evasion_distance: ``[N]`` [m].
        gamma_max: ``[N]`` path-angle bound [rad].
    """

    pos: np.ndarray
    vel: np.ndarray
    psi: np.ndarray
    gamma: np.ndarray
    swarm: np.ndarray
    mates: Neighbors
    target: np.ndarray
    partner: np.ndarray
    min_interval: np.ndarray
    collision_radius: np.ndarray
    speed: np.ndarray
    threats: Neighbors
    common: np.ndarray
    evasion_distance: np.ndarray
    gamma_max: np.ndarray


@dataclass(eq=False, slots=True)
class RuleOutput:
    """What a rule asks of every UAV.

    Attributes:
        psi, gamma: desired track deflection and inclination ``[N]`` [rad].
        active: ``[N]`` bool, where the rule has something to act on.
        gain: ``[N]`` factor (>= 0) on the rule's scenario weight, for rules whose weight depends on
            the situation (the seed's evasion weight, eq. 32); ``None`` means 1.
    """

    psi: np.ndarray
    gamma: np.ndarray
    active: np.ndarray
    gain: np.ndarray | None = None

    @classmethod
    def empty(cls, n: int) -> RuleOutput:
        """Uninitialised arrays for ``n`` UAVs (a rule's ``fn`` fills them), no gain."""
        return cls(np.empty(n), np.empty(n), np.empty(n, dtype=np.bool_))


@dataclass(frozen=True)
class Rule:
    """A named flight rule.

    ``fn(sense, out=None) -> RuleOutput`` is the compiled rule; it fills ``out`` in place when given
    (the simulator passes rows of its preallocated ``[R, N]`` arrays, with ``out.gain`` preset to 1)
    and allocates otherwise. ``reference(sense) -> RuleOutput`` is its NumPy oracle.
    """

    name: str
    fn: Callable[..., RuleOutput]
    reference: Callable[[Sense], RuleOutput]
    equation: str


#: below this length a direction vector is "nothing to act on"
EPS = 1e-9


@jit(inline="always")
def angles_of(dx: float, dy: float, dz: float) -> tuple[float, float]:
    """Track angles of a direction vector: the line-of-sight angles of the seed's rules.

    ``psi = atan2(dy, dx)``, ``gamma = atan2(dz, hypot(dx, dy))``.
    """
    return math.atan2(dy, dx), math.atan2(dz, math.hypot(dx, dy))


def angles_of_reference(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """NumPy twin of :func:`angles_of` for ``d`` shaped ``[N, 3]``."""
    return np.arctan2(d[:, 1], d[:, 0]), np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))


def output_from_directions(d: np.ndarray, active: np.ndarray, psi, gamma) -> RuleOutput:
    """NumPy helper for the references: angles of ``d`` where active, the current angles elsewhere."""
    active = active & (np.linalg.norm(d, axis=1) > EPS)
    p, g = angles_of_reference(d)
    return RuleOutput(np.where(active, p, psi), np.where(active, g, gamma), active)
