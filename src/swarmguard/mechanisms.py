"""The evasion mechanisms: which weights and distances apply when (seed §3.1, §3.2, §5.1).

Per swarm, each step, from the threats its members sense within the detection distance:

- ``none``: the normal weights always (the evasion rule acts only if its normal weight is > 0).
- ``overall`` (§3.1): once any member detects a threat, every member flies the *overall* weights
  (a large cohesion weight) and evades the swarm's common threat picture: the swarm turns as one.
- ``member`` (§3.2): once any member detects a threat, every member flies the *member* weights
  (cohesion reduced). While a threat is inside the extended distance of any member, the minimum
  interval grows from its normal to its expanded value, so the swarm opens and lets the threat
  through. Each member evades its own threats inside the evasion distance. A member that holds
  on its destination keeps the normal interval: there is no route left to open the swarm for,
  and two swarms holding in sight of each other would otherwise stay open for as long as they
  hold (docs/model.md, "At a hold, the member mechanism does not open the swarm"). Nor does
  a threat that holds open another swarm: it passes through nobody (it is still evaded inside
  the evasion distance, and filtered). Each member looks at its nearest threat only.

When no member senses a threat any more, the normal weights and interval return and the swarm
re-forms. The mode in force is kept in ``SwarmState.mode`` (see :data:`MODES`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ._jit import jit
from .neighbors import Neighbors
from .params import FlightParams

__all__ = ["MECHANISMS", "MODES", "Decision", "decide", "decide_reference", "normal_decision"]

#: scenario names of the mechanisms, by code
MECHANISMS = ("none", "overall", "member")
#: ``SwarmState.mode`` values: normal flight, overall evasion, member evasion, member with the
#: interval expanded
MODES = ("normal", "overall", "member", "member-expanded")


@dataclass(frozen=True, eq=False)
class Decision:
    """What the mechanisms decided for this step.

    Attributes:
        weights: ``[N, R]`` rule weights in force.
        min_interval: ``[N]`` the dispersion distance in force [m].
        common: ``[N]`` bool, evade the swarm's common threat picture.
        mode: ``[N]`` int8 index into :data:`MODES`.
    """

    weights: np.ndarray
    min_interval: np.ndarray
    common: np.ndarray
    mode: np.ndarray


@functools.lru_cache(maxsize=16)
def _idle(n: int) -> tuple[np.ndarray, np.ndarray]:
    common, mode = np.zeros(n, bool), np.zeros(n, np.int8)
    common.flags.writeable = mode.flags.writeable = False
    return common, mode


def normal_decision(params: FlightParams) -> Decision:
    """Normal weights and interval for every UAV (no mechanism, or nothing detected)."""
    common, mode = _idle(params.n)
    return Decision(params.weights, params.min_interval, common, mode)


@jit
def _decide_kernel(swarm, idx, dist, mech, extended_d, w_normal, w_overall, w_member, d_normal,
                   d_expanded, n_swarms, held, weights, interval, common, mode):  # fmt: skip
    # two passes: what each swarm senses, then what each member flies. ``held``: [N] bool, or
    # empty (nobody holds)
    detected = np.zeros(n_swarms, np.bool_)
    extended = np.zeros(n_swarms, np.bool_)
    n = swarm.shape[0]
    for i in range(n):
        if idx[i] >= 0:
            detected[swarm[i]] = True
            # a threat that holds on its destination is passing through nobody: it does not
            # open the swarm (it is still evaded inside D_e, and filtered)
            if dist[i] < extended_d[i] and not (held.shape[0] > 0 and held[idx[i]]):
                extended[swarm[i]] = True
    for i in range(n):
        s = swarm[i]
        overall = mech[i] == 1 and detected[s]
        member = mech[i] == 2 and detected[s]
        expanded = mech[i] == 2 and extended[s] and not (held.shape[0] > 0 and held[i])
        src = w_overall if overall else (w_member if member else w_normal)
        for r in range(weights.shape[1]):
            weights[i, r] = src[i, r]
        interval[i] = d_expanded[i] if expanded else d_normal[i]
        common[i] = overall
        mode[i] = 1 if overall else (3 if expanded else (2 if member else 0))


def decide(
    swarm: np.ndarray, threats: Neighbors, params: FlightParams, held: np.ndarray | None = None
) -> Decision:
    """Apply every swarm's mechanism to this step's threat picture: one compiled pass over the
    UAVs (:func:`decide_reference` is its NumPy oracle). ``held``: ``[N]`` bool, the UAVs that
    hold on their destination (they keep the normal interval, and as a member's nearest threat
    they do not open its swarm), or None (nobody holds)."""
    if not params.any_mechanism:
        return normal_decision(params)
    n = swarm.shape[0]
    weights, interval = np.empty_like(params.weights), np.empty(n)
    common, mode = np.empty(n, np.bool_), np.empty(n, np.int8)
    _decide_kernel(
        swarm, threats.idx[:, 0], threats.dist[:, 0], params.mechanism, params.extended,
        params.weights, params.weights_overall, params.weights_member, params.min_interval,
        params.expanded_interval, params.n_swarms, _NO_HOLD if held is None else held, weights,
        interval, common, mode,
    )  # fmt: skip
    return Decision(weights=weights, min_interval=interval, common=common, mode=mode)


#: ``held`` for :func:`_decide_kernel` when nobody holds
_NO_HOLD = np.zeros(0, np.bool_)


def decide_reference(
    swarm: np.ndarray, threats: Neighbors, params: FlightParams, held: np.ndarray | None = None
) -> Decision:
    """Apply every swarm's mechanism to this step's threat picture (vectorised over UAVs; as
    :func:`decide`)."""
    mech = params.mechanism
    if not params.any_mechanism:
        return normal_decision(params)
    s = params.n_swarms
    sensed = threats.idx[:, 0] >= 0
    detected = np.bincount(swarm, weights=sensed, minlength=s)[swarm] > 0
    inside = sensed & (threats.dist[:, 0] < params.extended)
    if held is not None:
        inside &= ~held[np.where(sensed, threats.idx[:, 0], 0)]
    extended = np.bincount(swarm, weights=inside, minlength=s)[swarm] > 0
    overall = (mech == 1) & detected
    member = (mech == 2) & detected
    expanded = (mech == 2) & extended
    if held is not None:
        expanded &= ~held
    weights = np.where(
        overall[:, None],
        params.weights_overall,
        np.where(member[:, None], params.weights_member, params.weights),
    )
    mode = np.where(overall, 1, np.where(expanded, 3, np.where(member, 2, 0))).astype(np.int8)
    return Decision(
        weights=weights,
        min_interval=np.where(expanded, params.expanded_interval, params.min_interval),
        common=overall,
        mode=mode,
    )
