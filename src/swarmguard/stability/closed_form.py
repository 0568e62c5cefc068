"""Closed forms of the swarm's relative equilibria and their eigenvalues (docs/stability.md §2–§3).

:func:`pair_analysis` gives the relative equilibrium of two members (a ring: both on one circle,
turning at one rate) and its eigenvalues as functions of V, k_psi, k_gamma, the distance and the
weights. :func:`ring_analysis` gives the n-member result: the seed's virtual-member (centroid)
reduction, and the exact spectrum of the regular ring under cohesion. Eigenvalues are in 1/s
(continuous time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["PairAnalysis", "RingAnalysis", "pair_analysis", "ring_analysis"]


@dataclass(frozen=True)
class PairAnalysis:
    """Two identical members at their ring equilibrium (docs/stability.md §2).

    Attributes:
        theta: angle between each member's heading and its line of sight to the other [rad]
            (member 1 flies ``lambda + theta``, member 2 ``lambda + pi + (pi - theta)``).
        distance: equilibrium distance r* [m].
        omega: common turn rate [rad/s] (negative: clockwise with the construction of
            :func:`guess`).
        dispersion_active: whether r* < d_min (the dispersion rule acts at the equilibrium).
        horizontal: ``[3]`` complex eigenvalues [1/s] of (r, theta_1, theta_2): the pair
            ``(sigma, r)`` and the difference mode ``-k_psi (1 + alpha)``.
        vertical: ``[3]`` (3-D only, else empty) eigenvalues of (z_2 - z_1, gamma_1, gamma_2).
        conditions: name -> (holds, text): what the derivation needs (docs §2.5).
    """

    theta: float
    distance: float
    omega: float
    dispersion_active: bool
    horizontal: np.ndarray
    vertical: np.ndarray
    conditions: dict

    @property
    def eigenvalues(self) -> np.ndarray:
        """All non-symmetry eigenvalues (horizontal then vertical) [1/s]."""
        return np.concatenate([self.horizontal, self.vertical])

    @property
    def valid(self) -> bool:
        """Every condition of the derivation holds (the closed form describes the simulator)."""
        return all(ok for ok, _ in self.conditions.values())


def _quadratic_roots(b: float, c: float) -> np.ndarray:
    """Roots of mu^2 + b mu + c = 0 (complex), larger real part first."""
    disc = complex(b * b - 4.0 * c)
    s = np.sqrt(disc)
    return np.array([(-b + s) / 2.0, (-b - s) / 2.0])


def pair_analysis(
    speed: float,
    k_psi: float,
    k_gamma: float = 1.0,
    cohesion: float = 1.0,
    following: float = 0.0,
    alliance: float = 0.0,
    dispersion: float = 0.0,
    min_interval: float = 60.0,
    detection: float = 500.0,
    psi_rate_max: float = math.inf,
    planar: bool = True,
) -> PairAnalysis:
    """Closed-form ring equilibrium and eigenvalues of two members (docs/stability.md §2, eqs S1–S12).

    With c = cohesion + following (for two members both steer along the line of sight),
    a = alliance, d = dispersion when active and W = c + a + d:

    - equilibrium: theta* = (c + d) pi / (2 (c + 2a + d)), omega = k_psi pi (d - c) / (2 W),
      r* = 4 V W sin(theta*) / (k_psi pi (c - d));
    - horizontal: mu = -k_psi (1 + a/W) and the roots of
      mu^2 + k_psi ((c + d)/W) mu + (k_psi pi (c - d) / (2 W))^2 = 0;
    - vertical (3-D): mu = -k_gamma (c + d)/W and the roots of
      mu^2 + k_gamma ((c + d + 2a)/W) mu + 2 V k_gamma (c - d) / (W r*) = 0.

    Dispersion is taken as active when the ring it would give is inside d_min. The returned
    ``conditions`` say whether the ring exists as the simulator flies it (unsaturated, inside the
    detection distance, the dispersion activity consistent). Units: m, m/s, 1/s.
    """
    c, a = cohesion + following, alliance
    if c <= 0:
        raise ValueError("the ring needs cohesion + following > 0")

    def ring(d):
        w = c + a + d
        theta = (c + d) * math.pi / (2.0 * (c + 2.0 * a + d))
        omega = k_psi * math.pi * (d - c) / (2.0 * w)
        r = 4.0 * speed * w * math.sin(theta) / (k_psi * math.pi * (c - d)) if c > d else math.inf
        return w, theta, omega, r

    w, theta, omega, r = ring(0.0)
    active = False
    if dispersion > 0 and r < min_interval:
        active = True
        w, theta, omega, r = ring(dispersion)
    d = dispersion if active else 0.0
    alpha = a / w
    horizontal = np.concatenate(
        [
            _quadratic_roots(k_psi * (c + d) / w, (k_psi * math.pi * (c - d) / (2.0 * w)) ** 2),
            [complex(-k_psi * (1.0 + alpha))],
        ]
    )
    vertical = np.empty(0, complex)
    if not planar:
        vertical = np.concatenate(
            [
                _quadratic_roots(
                    k_gamma * (c + d + 2.0 * a) / w, 2.0 * speed * k_gamma * (c - d) / (w * r)
                ),
                [complex(-k_gamma * (c + d) / w)],
            ]
        )
    conditions = {
        "cohesion beats dispersion": (c > d, f"c = {c:g} > d = {d:g} (active dispersion)"),
        "dispersion consistent": (
            (r < min_interval) == active if math.isfinite(r) else False,
            f"r* = {r:.4g} m {'<' if active else '>='} d_min = {min_interval:g} m",
        ),
        "turn rate unsaturated": (
            abs(omega) < psi_rate_max,
            f"|omega| = {abs(omega):.4g} < psi_rate_max = {psi_rate_max:.4g} rad/s",
        ),
        "in detection range": (r < detection, f"r* = {r:.4g} m < D = {detection:g} m"),
    }
    return PairAnalysis(theta, r, omega, active, horizontal, vertical, conditions)


@dataclass(frozen=True)
class RingAnalysis:
    """n members on a regular ring under cohesion (docs/stability.md §3).

    Attributes:
        radius: ring radius rho* = 2 V / (k_psi pi) [m]; omega = -V / rho* [rad/s].
        reduced: the virtual-member (centroid) reduction: the eigenvalues of one member pursuing
            the swarm's centroid, ``[2]`` horizontal (+ ``[2]`` vertical in 3-D) [1/s].
        exact: the full ring's non-symmetry spectrum ``[3N - 3]`` (planar) or ``[5N - 4]`` (3-D),
            zero modes included (the n - 3 shape modes along the family of rings, n >= 4).
        exact_where: for each of ``exact``, which block it comes from: ``"reduced"`` where the
            reduction is exact (the centroid does not move), ``"centroid"`` (m = ±1 modes, the
            reduction is not exact), ``"neutral"`` (shape modes), ``"mean"`` (3-D common climb).
    """

    n: int
    radius: float
    omega: float
    reduced: np.ndarray
    exact: np.ndarray
    exact_where: tuple


def ring_analysis(
    n: int, speed: float, k_psi: float, k_gamma: float = 1.0, planar: bool = True
) -> RingAnalysis:
    """Virtual-member reduction and exact spectrum of a regular ring of ``n >= 2`` (cohesion only).

    The direction from member i to the centroid of the others is the direction to the swarm's
    centroid c, exactly: c_i - p_i = n (c - p_i) / (n - 1). So each member pursues c (the
    virtual member of the seed's §4.3.2). Where c does not move that is a two-body pursuit of a
    fixed point, whose eigenvalues are those of the pair: mu^2 + k mu + (k pi / 2)^2 = 0. Where c
    moves (the m = ±1 Fourier modes, n >= 3) the eigenvalues are
    -k/2 + i (k/2) (pi/2 ± sqrt(pi^2/4 - 1)) and their conjugates (docs §3.3).
    Needs: every member senses every other, no dispersion at the ring, unsaturated turn rate.
    """
    if n < 2:
        raise ValueError("a ring needs n >= 2")
    k = k_psi
    rho = 2.0 * speed / (k * math.pi)
    pair = _quadratic_roots(k, (k * math.pi / 2.0) ** 2)
    vert = _quadratic_roots(k_gamma, k_gamma * speed / rho)
    reduced = pair if planar else np.concatenate([pair, vert])
    ev, where = [], []
    # m = 0: radius and heading; (the rotation zero is a symmetry, not listed)
    ev += list(pair)
    where += ["reduced"] * 2
    if n == 2:
        ev.append(complex(-k))
        where.append("centroid")
    else:
        s = math.sqrt(math.pi**2 / 4.0 - 1.0)
        for sign in (1.0, -1.0):
            mu = complex(-k / 2.0, k / 2.0 * (math.pi / 2.0 + sign * s))
            ev += [mu, mu.conjugate()]
            where += ["centroid"] * 2
        for _ in range(n - 3):  # m = 2 .. n-2: each member pursues a fixed centroid
            ev += [*pair, 0j]
            where += ["reduced", "reduced", "neutral"]
    if not planar:
        ev.append(complex(-k_gamma))
        where.append("mean")
        for _ in range(n - 1):
            ev += list(vert)
            where += ["reduced"] * 2
    return RingAnalysis(n, rho, -speed / rho, reduced, np.asarray(ev), tuple(where))
