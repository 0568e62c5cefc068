"""The six rules of :data:`RULES` and the blend in one compiled call, for small swarms (issue 15).

At N = 10 a step is almost all fixed cost per compiled call (1.5–4 µs of dispatch each, whatever it
computes), and the rule table alone makes seven (six rules, the blend) with Python between them.
:func:`rules_and_blend` runs the same seven kernels, their serial builds, and the flight
directions before them, from one compiled function: one dispatch. It is what the step uses below
the parallel threshold for the default rule table; above it, or for any other table, the step
calls each rule in turn (the multi-call path), and the NumPy reference stays the oracle of both.
The kernels are the very functions the multi-call path runs, so the two give identical bits
(tests/test_fused.py).
"""

from __future__ import annotations

import numpy as np

from .._jit import jit
from ..kinematics import _unit_velocity_kernel
from . import alliance, cohesion, dispersion, evasion, following, homing
from .blend import _kernel as _blend_kernel
from .blend import holding

__all__ = ["ORDER", "rules_and_blend"]

#: the rule table the fused call computes, in its row order (must be ``rules.RULES``' names)
ORDER = ("cohesion", "following", "homing", "dispersion", "alliance", "evasion")
#: the evasion rule's row (the blend's hold case leaves a UAV it acts for to eq. (8))
_EVADING = ORDER.index("evasion")

_cohesion = cohesion._kernel.serial
_following = following._kernel.serial
_homing = homing._kernel.serial
_dispersion = dispersion._kernel.serial
_alliance = alliance._kernel.serial
_evasion = evasion._kernel.serial
_share = evasion._share
_IN_ORDER = evasion._IN_ORDER
_blend = _blend_kernel.serial
_unit_velocity = _unit_velocity_kernel.serial


@jit
def _silence(r, psi, gamma, psi_k, gamma_k, active_k):
    """A rule with weight 0 everywhere: its row holds the current angles, inactive (as the
    multi-call step writes it)."""
    psi_k[r, :] = psi
    gamma_k[r, :] = gamma
    active_k[r, :] = False


@jit
def _fused(
    unit, pos, vel, speed, psi, gamma, swarm, mates, partner, target, dmin, rc, tidx, tdist, d_e,
    gmax, common, silent, weights, held, worst, psi_k, gamma_k, active_k, gain_k, dpsi, dgamma,
):  # fmt: skip
    if unit:  # the flight directions, as kinematics.unit_velocity computes them
        _unit_velocity(psi, gamma, vel)
    if silent[0]:
        _silence(0, psi, gamma, psi_k, gamma_k, active_k)
    else:
        _cohesion(pos, psi, gamma, mates, psi_k[0], gamma_k[0], active_k[0])
    if silent[1]:
        _silence(1, psi, gamma, psi_k, gamma_k, active_k)
    else:
        _following(pos, psi, gamma, mates, partner, psi_k[1], gamma_k[1], active_k[1])
    if silent[2]:
        _silence(2, psi, gamma, psi_k, gamma_k, active_k)
    else:
        _homing(pos, psi, gamma, target, psi_k[2], gamma_k[2], active_k[2])
    if silent[3]:
        _silence(3, psi, gamma, psi_k, gamma_k, active_k)
    else:
        _dispersion(
            pos, vel, speed, psi, gamma, mates, dmin, rc, psi_k[3], gamma_k[3], active_k[3],
            gain_k[3],
        )  # fmt: skip
    if silent[4]:
        _silence(4, psi, gamma, psi_k, gamma_k, active_k)
    else:
        _alliance(vel, psi, gamma, mates, psi_k[4], gamma_k[4], active_k[4])
    if silent[5]:
        _silence(5, psi, gamma, psi_k, gamma_k, active_k)
    else:
        _evasion(
            pos, psi, gamma, speed, vel, target, common, tidx, tdist, d_e, rc, gmax, worst,
            psi_k[5], gamma_k[5], active_k[5], gain_k[5],
        )  # fmt: skip
        n_swarms = 0
        any_common = False
        for i in range(swarm.shape[0]):
            any_common = any_common or common[i]
            n_swarms = max(n_swarms, swarm[i] + 1)
        if any_common:
            _share(swarm, psi, common, psi_k[5], active_k[5], gain_k[5], n_swarms, _IN_ORDER)
    _blend(psi, gamma, psi_k, gamma_k, active_k, gain_k, weights, held, _EVADING, dpsi, dgamma)


def rules_and_blend(
    pos, vel, speed, psi, gamma, swarm, mates, partner, target, min_interval, collision_radius,
    threats, evasion_distance, gamma_max, common, silent, weights, rows=None, held=None,
):  # fmt: skip
    """The rule rows ``(psi_k, gamma_k, active_k, gain_k)`` (``[6, N]`` each, rows in
    :data:`ORDER`) and the blend's ``(dpsi, dgamma)`` (``[N]`` [rad]) in one compiled call.

    Args are the step's ``Sense`` fields (``mates``, ``threats``: :class:`Neighbors`), ``silent``
    the ``[6]`` bool rules to skip (or None), ``weights`` the ``[N, 6]`` rule weights in force,
    ``rows`` the four ``[6, N]`` row arrays to write (gain filled with 1), or None (new ones).
    ``vel`` None: the unit flight directions are computed inside the call (eqs 1–3, V = 1).
    ``held``: ``[N]`` bool, the UAVs that hold on their last waypoint (the blend's hold case), or
    None (none does).
    """
    n = psi.shape[0]
    unit = vel is None
    if unit:
        vel = np.empty((n, 3))
    if rows is None:
        r_n = (len(ORDER), n)
        rows = np.empty(r_n), np.empty(r_n), np.empty(r_n, dtype=np.bool_), np.ones(r_n)
    psi_k, gamma_k, active_k, gain_k = rows
    dpsi, dgamma = np.empty(n), np.empty(n)
    worst = np.empty((n, 2 * evasion._N_CAND + 1))
    if silent is None:
        silent = np.zeros(len(ORDER), np.bool_)
    _fused(
        unit, pos, vel, speed, psi, gamma, swarm, mates.idx, partner, target, min_interval,
        collision_radius, threats.idx, threats.dist, evasion_distance, gamma_max, common,
        silent, weights, holding(held, n), worst, psi_k, gamma_k, active_k, gain_k, dpsi, dgamma,
    )  # fmt: skip
    return (psi_k, gamma_k, active_k, gain_k), (dpsi, dgamma)
