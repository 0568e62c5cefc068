"""Weighted, wrapped blend of the active rules' deviations: seed eqs (8)–(9).

``dpsi_i = sum_k w_ik g_ik a_ik wrap(psi_k - psi_i) / sum_k w_ik g_ik a_ik`` (and likewise for gamma),
with ``a_ik`` the activity of rule k for UAV i and ``g_ik`` the rule's situational gain (1 for a
constant-weight rule). Where no rule with positive weight is active the deviation
is zero: the UAV flies straight.

**At the hold, a mean that points away from what the rules ask for** (issue 11, docs/model.md §2).
``wrap`` cuts the circle straight behind the UAV. A rule asking for an about-turn (its target
behind, say +170°) and a rule asking for a turn the other way (a mate on the other side, say
−100°) then average to about 0: the UAV flies straight on, away from both. En route this passes,
since the target moves on; at a *hold* (the swarm loiters on its last waypoint) the target stays,
and two members side by side, each with the hold point behind and the other on the side of it,
fly straight out together for good. So for a UAV that holds (``held``) and has no threat to
evade (the evasion rule inactive: its conflict-free heading is reached by turning the way it
says, through headings it tested), where some deviation
exceeds 90°, the mean is checked against the rules' resultant direction
``m = atan2(sum w sin d_k, sum w cos d_k)``; where it lies more than 90° from ``m`` (it has a
negative component along what the rules ask for together), each deviation is taken about ``m``,
``d_k = m + wrap(d_k - m)``, so the cut lies opposite ``m``, and the mean is clipped to [−π, π].
Everywhere else it is eq. (8) unchanged: en route, and in the pair and ring analyses of
docs/stability.md (no homing there), whose rings rest on the seed's cut.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel, prange
from ..kinematics import _wrap, wrap_angle

__all__ = ["AGAINST", "HALF_PI", "blend", "blend_reference"]

#: a rule deviation beyond this [rad] can straddle the seed's cut
HALF_PI = 0.5 * math.pi
#: the blend's mean is "against the rules" where their agreement with it,
#: sum_k w_k cos(d_k - mean) / sum_k w_k (1: all ask for the mean's heading), is below -AGAINST
AGAINST = 0.25


@kernel(cost=8)  # one pass over the R rules per UAV (two more at a hold, rules far apart)
def _kernel(
    psi, gamma, psi_k, gamma_k, active_k, gain_k, weights, held, evading, out_dpsi, out_dgamma
):  # fmt: skip
    n_rules = psi_k.shape[0]
    for i in prange(psi.shape[0]):
        sw = sp = sg = 0.0
        far = False
        for r in range(n_rules):
            if active_k[r, i]:
                w = weights[i, r] * gain_k[r, i]
                d = _wrap(psi_k[r, i] - psi[i])
                sw += w
                sp += w * d
                sg += w * (gamma_k[r, i] - gamma[i])
                far = far or (w > 0.0 and abs(d) > HALF_PI)
        if sw > 0.0:
            out_dpsi[i] = sp / sw
            out_dgamma[i] = sg / sw
            # the mean against the rules' resultant, at a hold with no threat to evade
            if far and held[i] and not (evading >= 0 and active_k[evading, i]):
                sc = ss = 0.0
                for r in range(n_rules):
                    if active_k[r, i]:
                        w = weights[i, r] * gain_k[r, i]
                        d = _wrap(psi_k[r, i] - psi[i])
                        sc += w * math.cos(d)
                        ss += w * math.sin(d)
                m = math.atan2(ss, sc)
                # the rules' agreement with the mean's heading, sum w cos(d_k - mean) / sum w
                if (sc * math.cos(sp / sw) + ss * math.sin(sp / sw)) < -AGAINST * sw:
                    sp = 0.0
                    for r in range(n_rules):
                        if active_k[r, i]:
                            w = weights[i, r] * gain_k[r, i]
                            sp += w * (m + _wrap(_wrap(psi_k[r, i] - psi[i]) - m))
                    out_dpsi[i] = min(max(sp / sw, -math.pi), math.pi)
        else:
            out_dpsi[i] = 0.0
            out_dgamma[i] = 0.0


def blend(psi_k, gamma_k, active_k, gain_k, weights, psi, gamma, held=None, evading=-1):
    """Blend rule outputs into angle deviations (compiled).

    Args:
        psi_k, gamma_k: ``[R, N]`` desired angles per rule [rad]; active_k: ``[R, N]`` bool.
        gain_k: ``[R, N]`` situational weight factors (>= 0).
        weights: ``[N, R]`` rule weights (>= 0).
        psi, gamma: ``[N]`` current angles [rad].
        held: ``[N]`` bool, the UAV holds (loiters on its last waypoint), or None (none does).
        evading: the row of the evasion rule (a UAV it is active for keeps eq. (8)), or -1.

    Returns:
        ``(dpsi, dgamma)``, each ``[N]`` [rad]: eqs (8)–(9), and at a hold the cut moved where
        the mean points more than 90° from the rules' resultant (the module doc).
    """
    n = psi.shape[0]
    dpsi, dgamma = np.empty(n), np.empty(n)
    held = holding(held, n)
    _kernel(psi, gamma, psi_k, gamma_k, active_k, gain_k, weights, held, evading, dpsi, dgamma)
    return dpsi, dgamma


def holding(held, n: int) -> np.ndarray:
    """``held`` as the kernel's ``[N]`` bool array (None: no UAV holds)."""
    if held is None:
        return np.zeros(n, np.bool_)
    return np.ascontiguousarray(held, dtype=np.bool_)


def blend_reference(
    psi_k, gamma_k, active_k, gain_k, weights, psi, gamma, held=None, evading=-1
):  # fmt: skip
    """NumPy oracle of :func:`blend`."""
    w = np.where(active_k, weights.T * gain_k, 0.0)
    sw = w.sum(axis=0)
    d = wrap_angle(psi_k - psi[None, :])
    sp = (w * d).sum(axis=0)
    sg = (w * (gamma_k - gamma[None, :])).sum(axis=0)
    ok = sw > 0.0
    safe = np.where(ok, sw, 1.0)
    mean = sp / safe
    far = ((w > 0.0) & (np.abs(d) > HALF_PI)).any(axis=0) & holding(held, psi.shape[0])
    if evading >= 0:
        far &= ~active_k[evading]
    sc, ss = (w * np.cos(d)).sum(axis=0), (w * np.sin(d)).sum(axis=0)
    m = np.arctan2(ss, sc)
    moved = far & (sc * np.cos(mean) + ss * np.sin(mean) < -AGAINST * sw)
    about = (w * (m[None, :] + wrap_angle(d - m[None, :]))).sum(axis=0) / safe
    dpsi = np.where(moved, np.clip(about, -math.pi, math.pi), mean)
    return np.where(ok, dpsi, 0.0), np.where(ok, sg / safe, 0.0)
