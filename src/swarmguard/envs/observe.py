"""What a learning UAV observes: its own state, its k nearest mates and threats, in its own frame.

One observation is a flat ``float32`` vector of fixed size, padded, with masks (see
:class:`Layout`): RL libraries take a flat Box, and a flat row per UAV keeps the per-step cost one
array operation for every agent at once.

The own frame of UAV i turns the geographic frame (x east, y north, z up) by ``-psi_i`` about the
vertical: x ahead (in the horizontal plane), y to the left, z up, as the pair tables' relative
state (``safety.filter.relative_states``). Distances are divided by the UAV's detection distance,
so a sensed neighbour lies within the unit ball.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .._jit import jit, kernel, prange
from ..kinematics import wrap_angle

__all__ = [
    "MAX_LOG_DISTANCE",
    "MAX_RANGE",
    "NEIGHBOR_FEATURES",
    "OWN_FEATURES",
    "Layout",
    "contacts",
    "contacts_reference",
    "observe",
    "observe_reference",
]

#: neighbour positions are clipped to this many detection distances (a sensed neighbour lies
#: within 1 when sensed; it may have moved one step since)
MAX_RANGE = 2.0
#: log(1 + target distance / detection) is clipped here (e^20 detection distances: the world's
#: size bound, 10,000 km, at a 1 m detection distance is e^16)
MAX_LOG_DISTANCE = 20.0

#: own features: path angle gamma [rad]; unit direction to the route target in the own frame (3);
#: log(1 + distance to the target / detection); 1 if the UAV has a target (else the 4 before are 0)
OWN_FEATURES = ("gamma", "target_x", "target_y", "target_z", "target_log_distance", "has_target")
#: per neighbour: position in the own frame / detection (3); cos and sin of the relative heading
#: wrap(psi_j - psi_i); relative path angle gamma_j - gamma_i [rad]
NEIGHBOR_FEATURES = ("x", "y", "z", "cos_heading", "sin_heading", "gamma")


@dataclass(frozen=True)
class Layout:
    """Where each part lies in an observation vector of ``size`` entries.

    ``[own (6) | mates (k_mates x 6) | threats (k_threats x 6) | mate mask (k_mates) |
    threat mask (k_threats)]``; neighbours nearest first, padding rows 0 with mask 0.
    """

    k_mates: int
    k_threats: int

    @property
    def own(self) -> slice:
        return slice(0, len(OWN_FEATURES))

    @property
    def mates(self) -> slice:
        a = len(OWN_FEATURES)
        return slice(a, a + self.k_mates * len(NEIGHBOR_FEATURES))

    @property
    def threats(self) -> slice:
        a = self.mates.stop
        return slice(a, a + self.k_threats * len(NEIGHBOR_FEATURES))

    @property
    def mate_mask(self) -> slice:
        return slice(self.threats.stop, self.threats.stop + self.k_mates)

    @property
    def threat_mask(self) -> slice:
        return slice(self.mate_mask.stop, self.mate_mask.stop + self.k_threats)

    @property
    def size(self) -> int:
        return self.threat_mask.stop

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)``: see :attr:`limits` (copies)."""
        low, high = self.limits
        return low.copy(), high.copy()

    @cached_property
    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` ``[size]`` float32: every observation lies within them (it is clipped
        to them: a neighbour position beyond :data:`MAX_RANGE` detection distances, a target
        beyond ``expm1(MAX_LOG_DISTANCE)`` of them)."""
        own_lo = [-math.pi, -1.0, -1.0, -1.0, 0.0, 0.0]
        own_hi = [math.pi, 1.0, 1.0, 1.0, MAX_LOG_DISTANCE, 1.0]
        nb_lo = [-MAX_RANGE] * 3 + [-1.0, -1.0, -2 * math.pi]
        nb_hi = [MAX_RANGE] * 3 + [1.0, 1.0, 2 * math.pi]
        k = self.k_mates + self.k_threats
        low = np.array(own_lo + nb_lo * k + [0.0] * k, np.float32)
        high = np.array(own_hi + nb_hi * k + [1.0] * k, np.float32)
        return low, high

    def split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """The parts of one observation ``[size]`` (or a batch ``[B, size]``) by name, the
        neighbour blocks shaped ``[..., k, 6]``."""
        f = len(NEIGHBOR_FEATURES)
        lead = obs.shape[:-1]
        return {
            "own": obs[..., self.own],
            "mates": obs[..., self.mates].reshape(*lead, self.k_mates, f),
            "threats": obs[..., self.threats].reshape(*lead, self.k_threats, f),
            "mate_mask": obs[..., self.mate_mask],
            "threat_mask": obs[..., self.threat_mask],
        }


def _neighbors(pos, psi, gamma, cos_p, sin_p, scale, rows, idx, k):
    """``[B, k, 6]`` features and ``[B, k]`` mask of the neighbours ``idx`` ``[B, >=k]`` of the
    UAVs ``rows`` ``[B]`` (one gather for every row: no per-UAV loop)."""
    idx = idx[:, :k]
    b, kk = idx.shape
    out = np.zeros((b, k, len(NEIGHBOR_FEATURES)))
    mask = np.zeros((b, k))
    if kk == 0 or b == 0:
        return out, mask
    valid = idx >= 0
    j = np.where(valid, idx, 0)
    d = pos[j] - pos[rows][:, None, :]
    c, s = cos_p[:, None], sin_p[:, None]
    inv = 1.0 / scale[:, None]
    out[:, :kk, 0] = (c * d[..., 0] + s * d[..., 1]) * inv
    out[:, :kk, 1] = (c * d[..., 1] - s * d[..., 0]) * inv
    out[:, :kk, 2] = d[..., 2] * inv
    rel = wrap_angle(psi[j] - psi[rows][:, None])
    out[:, :kk, 3] = np.cos(rel)
    out[:, :kk, 4] = np.sin(rel)
    out[:, :kk, 5] = gamma[j] - gamma[rows][:, None]
    out[:, :kk][~valid] = 0.0
    mask[:, :kk] = valid
    return out, mask


def observe_reference(
    layout: Layout,
    pos: np.ndarray,
    psi: np.ndarray,
    gamma: np.ndarray,
    detection: np.ndarray,
    target: np.ndarray,
    rows: np.ndarray,
    mates: np.ndarray,
    threats: np.ndarray,
) -> np.ndarray:
    """NumPy oracle of :func:`observe`: observations ``[B, layout.size]`` (float32) of the UAVs
    ``rows`` ``[B]``.

    Args:
        pos: ``[N, 3]`` [m]; psi, gamma: ``[N]`` [rad]; detection: ``[N]`` [m].
        target: ``[N, 3]`` route targets [m] (NaN: none).
        rows: the observing UAVs' indices.
        mates, threats: ``[B, k]`` sensed neighbour indices of those UAVs, nearest first, -1
            padding (``neighbors.Neighbors.idx`` rows).
    """
    b = rows.shape[0]
    out = np.zeros((b, layout.size))
    cos_p, sin_p = np.cos(psi[rows]), np.sin(psi[rows])
    scale = detection[rows]
    d = target[rows] - pos[rows]
    has = np.isfinite(d).all(axis=1)
    d = np.where(has[:, None], d, 0.0)
    dist = np.linalg.norm(d, axis=1)
    unit = d / np.where(dist > 0, dist, 1.0)[:, None]
    own = out[:, layout.own]
    own[:, 0] = gamma[rows]
    own[:, 1] = cos_p * unit[:, 0] + sin_p * unit[:, 1]
    own[:, 2] = cos_p * unit[:, 1] - sin_p * unit[:, 0]
    own[:, 3] = unit[:, 2]
    own[:, 4] = np.log1p(dist / scale)
    own[:, 5] = has
    for idx, k, part, mask in (
        (mates, layout.k_mates, layout.mates, layout.mate_mask),
        (threats, layout.k_threats, layout.threats, layout.threat_mask),
    ):
        feats, m = _neighbors(pos, psi, gamma, cos_p, sin_p, scale, rows, idx, k)
        out[:, part] = feats.reshape(b, -1)
        out[:, mask] = m
    low, high = layout.limits
    return np.clip(out, low, high).astype(np.float32)


@kernel
def _observe_kernel(rows, pos, cos_psi, sin_psi, gamma, detection, target, mates, threats, out):
    # every entry is written once, clipped to Layout.limits (its constants) as it is stored, in
    # one pass over the row; the body is not a compiled helper called per row (measured 1.6x
    # slower at 1,000 agents, inlined or not)
    f = 6
    km, kt = mates.shape[1], threats.shape[1]
    two_pi = 2.0 * math.pi
    for b in prange(rows.shape[0]):
        i = rows[b]
        c, s = cos_psi[i], sin_psi[i]
        inv = 1.0 / detection[i]
        o = out[b]
        px, py, pz, gi = pos[i, 0], pos[i, 1], pos[i, 2], gamma[i]
        o[0] = min(max(gi, -math.pi), math.pi)
        dx, dy, dz = target[i, 0] - px, target[i, 1] - py, target[i, 2] - pz
        if math.isfinite(dx) and math.isfinite(dy) and math.isfinite(dz):
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            u = 1.0 / dist if dist > 0.0 else 1.0
            o[1] = min(max((c * dx + s * dy) * u, -1.0), 1.0)
            o[2] = min(max((c * dy - s * dx) * u, -1.0), 1.0)
            o[3] = min(max(dz * u, -1.0), 1.0)
            o[4] = min(max(math.log1p(dist * inv), 0.0), MAX_LOG_DISTANCE)
            o[5] = 1.0
        else:
            for q in range(1, 6):
                o[q] = 0.0
        for part in range(2):
            k = km if part == 0 else kt
            base = 6 + (0 if part == 0 else km * f)
            mask = 6 + (km + kt) * f + (0 if part == 0 else km)
            for m in range(k):
                j = mates[b, m] if part == 0 else threats[b, m]
                a = base + m * f
                if j < 0:  # padding: zeros, mask 0
                    for q in range(f):
                        o[a + q] = 0.0
                    o[mask + m] = 0.0
                    continue
                ex, ey, ez = pos[j, 0] - px, pos[j, 1] - py, pos[j, 2] - pz
                o[a] = min(max((c * ex + s * ey) * inv, -MAX_RANGE), MAX_RANGE)
                o[a + 1] = min(max((c * ey - s * ex) * inv, -MAX_RANGE), MAX_RANGE)
                o[a + 2] = min(max(ez * inv, -MAX_RANGE), MAX_RANGE)
                # cos and sin of psi_j - psi_i from the UAVs' own: no trigonometry per pair
                o[a + 3] = min(max(cos_psi[j] * c + sin_psi[j] * s, -1.0), 1.0)
                o[a + 4] = min(max(sin_psi[j] * c - cos_psi[j] * s, -1.0), 1.0)
                o[a + 5] = min(max(gamma[j] - gi, -two_pi), two_pi)
                o[mask + m] = 1.0


def observe(layout, pos, psi, gamma, detection, target, rows, mates, threats) -> np.ndarray:
    """Observations ``[B, layout.size]`` (float32) of the UAVs ``rows`` ``[B]`` (compiled).

    Args:
        pos: ``[N, 3]`` [m]; psi, gamma: ``[N]`` [rad]; detection: ``[N]`` [m].
        target: ``[N, 3]`` route targets [m] (NaN: none).
        rows: the observing UAVs' indices.
        mates, threats: ``[B, k]`` sensed neighbour indices of those UAVs, nearest first, -1
            padding (``neighbors.Neighbors.idx`` rows); only the first
            ``layout.k_mates`` and ``layout.k_threats`` columns are read.
    """
    out = np.empty((rows.shape[0], layout.size), np.float32)
    _observe_kernel(
        np.ascontiguousarray(rows, np.int64), pos, np.cos(psi), np.sin(psi), gamma, detection,
        target, mates[:, : layout.k_mates], threats[:, : layout.k_threats], out,
    )  # fmt: skip
    return out


@jit(inline="always")
def contact_of(i, pos, radius, mates, threats):
    """``(collided, nearest_mate)`` of UAV i (see :func:`contacts`): compiled, for kernels."""
    hit = False
    near = np.inf
    for part in range(2):
        idx = mates if part == 0 else threats
        for m in range(idx.shape[1]):
            j = idx[i, m]
            if j < 0:
                continue
            dx, dy, dz = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2]
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            if d < max(radius[i], radius[j]):
                hit = True
            if part == 0 and d < near:
                near = d
    return hit, near


@jit
def _contacts_kernel(pos, radius, mates, threats, collided, nearest_mate):
    for i in range(pos.shape[0]):
        collided[i], nearest_mate[i] = contact_of(i, pos, radius, mates, threats)


def contacts(pos, radius, mates, threats) -> tuple[np.ndarray, np.ndarray]:
    """``(collided [N], nearest_mate [N])``: whether any of each UAV's sensed neighbours ``mates``
    ``[N, k]``, ``threats`` ``[N, k']`` (-1 padding) lies within the pair's collision radius (the
    larger of the two, ``radius`` ``[N]`` [m]) at ``pos``, and the distance [m] to its nearest
    sensed mate (``inf``: none). :func:`contacts_reference` is its NumPy oracle."""
    n = pos.shape[0]
    collided, nearest = np.empty(n, np.bool_), np.empty(n)
    _contacts_kernel(pos, radius, mates, threats, collided, nearest)
    return collided, nearest


def contacts_reference(pos, radius, mates, threats) -> tuple[np.ndarray, np.ndarray]:
    """NumPy oracle of :func:`contacts`."""
    nbr = np.concatenate([mates, threats], axis=1)
    valid = nbr >= 0
    j = np.where(valid, nbr, 0)
    d = np.where(valid, np.linalg.norm(pos[j] - pos[:, None, :], axis=2), np.inf)
    collided = (d < np.maximum(radius[:, None], radius[j])).any(axis=1)
    return collided, d[:, : mates.shape[1]].min(axis=1, initial=np.inf)
