"""What one step did: who collided, which learners left the area, the learners' reward terms and
their observations after the step.

:meth:`~swarmguard.envs.world.SwarmWorld.step` needs all of these from the same arrays: the
positions after the step and the neighbours the step sensed. The contacts, the area test, the
spacing term and the weighted reward are one compiled pass over the UAVs here (they were a kernel
and about fifteen NumPy operations on ``[N]`` and ``[B]`` arrays, each a call and a temporary;
benchmarks/README.md, "envs.py"); the route progress and the observations keep their own kernels
(``reward.progress_along_route``, ``observe.observe``: the observation written from a compiled
helper called per row measured slower, and one kernel for everything no faster).
:func:`outcome_reference` composes the NumPy twins of every term
(``observe.contacts_reference``, ``observe.observe_reference``,
``reward.progress_along_route_reference``, ``reward.spacing_term``, ``RewardWeights.total``); the
tests compare the two.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._jit import jit
from .observe import Layout, contact_of, contacts_reference, observe, observe_reference
from .reward import (
    RewardWeights,
    progress_along_route,
    progress_along_route_reference,
    spacing_term,
)

__all__ = ["Outcome", "outcome", "outcome_reference", "weight_vector"]


@dataclass(frozen=True, eq=False)
class Outcome:
    """A step's outcome for the learners ``[B]`` (rows in the order of ``rows``) and the world.

    Attributes:
        obs: ``[B, layout.size]`` float32 observations after the step.
        collided: ``[B]`` another UAV lies within the pair's collision radius after the step.
        left_area: ``[B]`` the learner is outside the area (and did not collide).
        progress, spacing: ``[B]`` the reward's first two terms, unweighted (``envs.reward``).
        reward: ``[B]`` the weighted reward.
        dead: ``[N]`` the UAVs that leave the world: every UAV that collided (learner or not),
            and the learners outside the area.
    """

    obs: np.ndarray
    collided: np.ndarray
    left_area: np.ndarray
    progress: np.ndarray
    spacing: np.ndarray
    reward: np.ndarray
    dead: np.ndarray


def weight_vector(weights: RewardWeights) -> np.ndarray:
    """``[5]`` the weights in the order of ``RewardWeights.total``'s terms (the kernel's form)."""
    w = weights
    return np.array([w.progress, w.spacing, w.collision, w.out_of_area, w.shield], dtype=float)


@jit
def _outcome_kernel(
    row_of, pos, mates, threats, radius, lo, hi, min_interval, weights, progress, shield,
    dead, collided, left_area, spacing, reward,
):  # fmt: skip
    for i in range(row_of.shape[0]):
        hit, near = contact_of(i, pos, radius, mates, threats)  # every sensed pair
        b = row_of[i]
        if b < 0:  # flown by the rules: it leaves the world if it collided
            dead[i] = hit
            continue
        out = False
        for a in range(3):
            out = out or pos[i, a] < lo[a] or pos[i, a] > hi[a]
        s = -min(max(1.0 - near / min_interval[i], 0.0), 1.0)  # reward.spacing_term
        la = out and not hit
        # the terms in RewardWeights.total's order (the same sums, so the same bits)
        reward[b] = (
            weights[0] * progress[b] + weights[1] * s - weights[2] * hit - weights[3] * la
            - weights[4] * shield[b]
        )  # fmt: skip
        collided[b], left_area[b], spacing[b] = hit, la, s
        dead[i] = hit or out


def outcome(
    layout: Layout,
    weights: np.ndarray,
    pos0: np.ndarray,
    state,
    params,
    target: np.ndarray,
    rows: np.ndarray,
    row_of: np.ndarray,
    mates: np.ndarray,
    threats: np.ndarray,
    area: tuple[np.ndarray, np.ndarray],
    shield: np.ndarray,
) -> Outcome:
    """The step's :class:`Outcome`: three compiled calls (route progress, the pass above,
    observations); :func:`outcome_reference` is its oracle.

    Args:
        layout: the observation layout.
        weights: ``[5]`` from :func:`weight_vector`.
        pos0: ``[N, 3]`` positions before the step [m]; state: the ``SwarmState`` after it.
        params: the world's ``FlightParams``.
        target: ``[N, 3]`` route targets after the step [m] (NaN: none).
        rows: ``[B]`` the learners' indices (sorted); row_of: ``[N]`` int64 their inverse, each
            UAV's learner row (-1: it flies the rules).
        mates, threats: ``[N, k]``, ``[N, k']`` the neighbours the step sensed (``Neighbors.idx``).
        area: ``(low [3], high [3])`` the box a learner must stay in [m].
        shield: ``[B]`` bool, the shield changed the learner's heading-rate command.
    """
    b = rows.shape[0]
    progress = progress_along_route(pos0, state.pos, state.waypoint, params, rows)
    dead = np.empty(state.n, np.bool_)
    collided, left_area = np.empty(b, np.bool_), np.empty(b, np.bool_)
    spacing, reward = np.empty(b), np.empty(b)
    _outcome_kernel(
        row_of, state.pos, mates, threats, params.collision_radius, area[0], area[1],
        params.min_interval, weights, progress, shield, dead, collided, left_area, spacing, reward,
    )  # fmt: skip
    all_learn = b == state.n  # the rows are sorted: B = N means all of them, in order
    obs = observe(
        layout, state.pos, state.psi, state.gamma, params.detection, target, rows,
        mates if all_learn else mates[rows], threats if all_learn else threats[rows],
    )  # fmt: skip
    return Outcome(obs, collided, left_area, progress, spacing, reward, dead)


def outcome_reference(
    layout, weights: RewardWeights, pos0, state, params, target, rows, mates, threats, area, shield
) -> Outcome:
    """NumPy oracle of :func:`outcome` (``rows`` ``[B]`` the learners' indices in place of
    ``row_of``, ``weights`` a ``RewardWeights``): the terms as their own twins compute them."""
    pos = state.pos
    hit_all, nearest = contacts_reference(pos, params.collision_radius, mates, threats)
    lo, hi = area
    out = ((pos[rows] < lo) | (pos[rows] > hi)).any(axis=1)
    hit = hit_all[rows]
    progress = progress_along_route_reference(pos0, pos, state.waypoint, params, rows)
    spacing = spacing_term(nearest[rows], params.min_interval[rows])
    left = out & ~hit
    reward = weights.total(progress, spacing, hit, left, shield)
    obs = observe_reference(
        layout, pos, state.psi, state.gamma, params.detection, target, rows, mates[rows],
        threats[rows],
    )  # fmt: skip
    dead = hit_all.copy()
    dead[rows] |= out
    return Outcome(obs, hit, left, progress, spacing, reward, dead)
