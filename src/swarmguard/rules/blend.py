"""Weighted, wrapped blend of the active rules' deviations: seed eqs (8)–(9).

``dpsi_i = sum_k w_ik g_ik a_ik wrap(psi_k - psi_i) / sum_k w_ik g_ik a_ik`` (and likewise for gamma),
with ``a_ik`` the activity of rule k for UAV i and ``g_ik`` the rule's situational gain (1 for a
constant-weight rule). Where no rule with positive weight is active the deviation
is zero: the UAV flies straight.
"""

from __future__ import annotations

import numpy as np

from .._jit import kernel, prange
from ..kinematics import _wrap, wrap_angle

__all__ = ["blend", "blend_reference"]


@kernel(cost=8)  # one pass over the R rules per UAV
def _kernel(psi, gamma, psi_k, gamma_k, active_k, gain_k, weights, out_dpsi, out_dgamma):
    n_rules = psi_k.shape[0]
    for i in prange(psi.shape[0]):
        sw = sp = sg = 0.0
        for r in range(n_rules):
            if active_k[r, i]:
                w = weights[i, r] * gain_k[r, i]
                sw += w
                sp += w * _wrap(psi_k[r, i] - psi[i])
                sg += w * (gamma_k[r, i] - gamma[i])
        if sw > 0.0:
            out_dpsi[i] = sp / sw
            out_dgamma[i] = sg / sw
        else:
            out_dpsi[i] = 0.0
            out_dgamma[i] = 0.0


def blend(psi_k, gamma_k, active_k, gain_k, weights, psi, gamma):
    """Blend rule outputs into angle deviations (compiled).

    Args:
        psi_k, gamma_k: ``[R, N]`` desired angles per rule [rad]; active_k: ``[R, N]`` bool.
        gain_k: ``[R, N]`` situational weight factors (>= 0).
        weights: ``[N, R]`` rule weights (>= 0).
        psi, gamma: ``[N]`` current angles [rad].

    Returns:
        ``(dpsi, dgamma)``, each ``[N]`` [rad].
    """
    n = psi.shape[0]
    dpsi, dgamma = np.empty(n), np.empty(n)
    _kernel(psi, gamma, psi_k, gamma_k, active_k, gain_k, weights, dpsi, dgamma)
    return dpsi, dgamma


def blend_reference(psi_k, gamma_k, active_k, gain_k, weights, psi, gamma):
    """NumPy oracle of :func:`blend`."""
    w = np.where(active_k, weights.T * gain_k, 0.0)
    sw = w.sum(axis=0)
    sp = (w * wrap_angle(psi_k - psi[None, :])).sum(axis=0)
    sg = (w * (gamma_k - gamma[None, :])).sum(axis=0)
    ok = sw > 0.0
    safe = np.where(ok, sw, 1.0)
    return np.where(ok, sp / safe, 0.0), np.where(ok, sg / safe, 0.0)
