"""Evasion: the sixth rule, turning away from the threat picture (seed eqs 28–32).

The seed's desired angles are the current ones plus transformation functions of where the threat lies
relative to the UAV: one in the horizontal plane (eqs 28–29) and one in the vertical plane
(eqs 30–31). With ``T`` the threat point (``threats.py``), ``psi_T``, ``gamma_T`` its line-of-sight
angles and ``beta = wrap(psi_T - psi)`` its bearing from the nose:

    psi_e   = wrap(psi_T - s (pi/2 + delta)),   s = +1 if beta > -beta_0 else -1
    gamma_e = -gamma_max sin(gamma_T)

The UAV flies ``delta`` beyond perpendicular to the line of sight, away from the threat's side. A
threat ahead or to the left makes it turn right. A threat to the right by more than ``beta_0`` makes
it turn left. The right-hand bias (``beta_0`` = 10°) settles head-on encounters the way the rules of
the air do, with both sides turning right. It also keeps the turn direction from flickering for a
threat dead ahead. Vertically, the UAV climbs from a threat below and dives from one above, in
proportion to the threat's elevation.

Evasion weight (eq. 32): zero at and beyond the evasion distance ``D_e``, growing without bound as
the threat closes to the collision radius::

    gain = (D_e - d) / (d - R_c)   for R_c < d < D_e,   GAIN_MAX for d <= R_c

The scenario's evasion weight multiplies this gain. Active where a threat is within ``D_e``.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel, prange
from ..kinematics import _wrap, wrap_angle
from .base import Rule, RuleOutput, Sense, angles_of, angles_of_reference

__all__ = ["BETA_0", "DELTA", "EVASION", "GAIN_MAX"]

#: beyond-perpendicular margin of the evasive heading [rad]
DELTA = math.radians(30.0)
#: right-hand bias: a threat up to this far right of the nose still makes the UAV turn right [rad]
BETA_0 = math.radians(10.0)
#: gain once the threat is inside the collision radius
GAIN_MAX = 1e6


@kernel
def _kernel(pos, psi, gamma, point, dist, d_e, rc, gmax, out_psi, out_gamma, out_active, out_gain):
    for i in prange(pos.shape[0]):
        out_psi[i], out_gamma[i], out_active[i] = psi[i], gamma[i], False
        d = dist[i]
        if not d < d_e[i]:  # also false for inf / NaN
            continue
        dx, dy, dz = point[i, 0] - pos[i, 0], point[i, 1] - pos[i, 1], point[i, 2] - pos[i, 2]
        if not dx * dx + dy * dy + dz * dz > 0.0:
            continue
        pt, gt = angles_of(dx, dy, dz)
        beta = _wrap(pt - psi[i])
        s = 1.0 if beta > -BETA_0 else -1.0
        out_psi[i] = _wrap(pt - s * (0.5 * math.pi + DELTA))
        out_gamma[i] = -gmax[i] * math.sin(gt)
        out_active[i] = True
        gap = d - rc[i]
        span = d_e[i] - d
        out_gain[i] = GAIN_MAX if gap * GAIN_MAX <= span else span / gap


def evasion(s: Sense, out: RuleOutput | None = None) -> RuleOutput:
    n = s.pos.shape[0]
    if out is None:
        out = RuleOutput(np.empty(n), np.empty(n), np.empty(n, dtype=np.bool_), np.ones(n))
    _kernel(
        s.pos, s.psi, s.gamma, s.threat_point, s.threat_distance, s.evasion_distance,
        s.collision_radius, s.gamma_max, out.psi, out.gamma, out.active, out.gain,
    )  # fmt: skip
    return out


def evasion_reference(s: Sense) -> RuleOutput:
    d = s.threat_distance
    rel = s.threat_point - s.pos
    active = (d < s.evasion_distance) & (np.nan_to_num(np.einsum("ij,ij->i", rel, rel)) > 0.0)
    pt, gt = angles_of_reference(np.nan_to_num(rel))
    beta = wrap_angle(pt - s.psi)
    sign = np.where(beta > -BETA_0, 1.0, -1.0)
    psi_e = wrap_angle(pt - sign * (0.5 * np.pi + DELTA))
    gamma_e = -s.gamma_max * np.sin(gt)
    gap = d - s.collision_radius
    span = s.evasion_distance - d
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.where(gap * GAIN_MAX <= span, GAIN_MAX, span / gap)
    return RuleOutput(
        np.where(active, psi_e, s.psi),
        np.where(active, gamma_e, s.gamma),
        active,
        np.where(active, gain, 1.0),
    )


EVASION = Rule("evasion", evasion, evasion_reference, "seed eqs (28)-(32)")
