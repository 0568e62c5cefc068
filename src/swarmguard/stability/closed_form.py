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

__all__ = ["PairAnalysis", "RingAnalysis", "pair_analysis", "pwl_rate", "ring_analysis"]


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
        urgency: the dispersion rule's gain at r*, g* = (d_min - r*)/(r* - R_c) (0 if inactive);
            the effective dispersion weight is D = d g*.
        horizontal: ``[3]`` complex eigenvalues [1/s] of (r, theta_1, theta_2) on the *opening*
            side (the pair's distance growing, r' >= 0: the look-ahead time t_c is 0). Without
            active dispersion this is the whole horizontal spectrum (the field is smooth).
        closing: ``[3]`` the same on the *closing* side (r' < 0, t_c > 0: the look-ahead turns
            the dispersion direction); equal to ``horizontal`` when dispersion is inactive.
        matrices: ``(J_open, J_close)``, the two ``[3, 3]`` linearisations in (dr, sigma, delta).
        vertical: ``[3]`` (3-D only, else empty) eigenvalues of (z_2 - z_1, gamma_1, gamma_2).
        conditions: name -> (holds, text): what the derivation needs (docs §2.5).
    """

    theta: float
    distance: float
    omega: float
    dispersion_active: bool
    urgency: float
    horizontal: np.ndarray
    closing: np.ndarray
    matrices: tuple
    vertical: np.ndarray
    conditions: dict

    @property
    def piecewise(self) -> bool:
        """The field has a corner at the ring (active dispersion: docs §2.6)."""
        return self.dispersion_active

    @property
    def eigenvalues(self) -> np.ndarray:
        """Opening-side horizontal then vertical eigenvalues [1/s] (all of them when smooth)."""
        return np.concatenate([self.horizontal, self.vertical])

    @property
    def eigenvalues_closing(self) -> np.ndarray:
        """Closing-side horizontal then vertical eigenvalues [1/s]."""
        return np.concatenate([self.closing, self.vertical])

    @property
    def decay_rate(self) -> float:
        """The slowest decay rate of the pair [1/s]: -max Re over the spectrum when smooth; with
        active dispersion, that of the piecewise-linear horizontal dynamics (:func:`pwl_rate`)
        or the vertical block, whichever is slower."""
        ver = -float(self.vertical.real.max()) if self.vertical.size else math.inf
        if not self.piecewise:
            return min(-float(self.horizontal.real.max()), ver)
        return min(-pwl_rate(*self.matrices, switch=1), ver)

    @property
    def valid(self) -> bool:
        """Every condition of the derivation holds (the closed form describes the simulator)."""
        return all(ok for ok, _ in self.conditions.values())


def _quadratic_roots(b: float, c: float) -> np.ndarray:
    """Roots of mu^2 + b mu + c = 0 (complex), larger real part first."""
    disc = complex(b * b - 4.0 * c)
    s = np.sqrt(disc)
    return np.array([(-b + s) / 2.0, (-b - s) / 2.0])


def _sorted(mu: np.ndarray) -> np.ndarray:
    mu = np.asarray(mu, complex)
    return mu[np.lexsort((-mu.imag, -mu.real))]


def pwl_rate(
    j_plus: np.ndarray, j_minus: np.ndarray, switch: int = 1, turns: int = 400, seed: int = 0
) -> float:
    """Exponential rate [1/s] of the continuous piecewise-linear system x' = J+ x where
    x[switch] >= 0, J- x where x[switch] < 0 (the two share the plane x[switch] = 0).

    Integrated exactly (matrix exponentials), the switching times found by root finding, over
    ``turns`` crossings after as many again to settle; if a piece never returns to the plane the
    rate is that piece's own growth along its flow. Positive: it grows.
    """
    from scipy import linalg, optimize

    x = np.random.default_rng(seed).standard_normal(j_plus.shape[0])
    x /= np.linalg.norm(x)
    scale = max(np.abs(np.linalg.eigvals(j_plus)).max(), np.abs(np.linalg.eigvals(j_minus)).max())
    h = 0.05 / max(scale, 1e-12)
    steps = {True: linalg.expm(j_plus * h), False: linalg.expm(j_minus * h)}
    log_gain, time, counted = 0.0, 0.0, 0
    for crossing in range(2 * turns):
        side = bool(x[switch] >= 0) if abs(x[switch]) > 1e-13 else bool((j_plus @ x)[switch] > 0)
        jm = j_plus if side else j_minus
        y, t = x, 0.0
        for _ in range(int(2000 / 0.05)):  # up to 2000 / |mu| s in one piece
            y1 = steps[side] @ y
            if (y1[switch] >= 0) != side and abs(y1[switch]) > 1e-15:
                tc = optimize.brentq(
                    lambda s, y0=y, jj=jm: (linalg.expm(jj * s) @ y0)[switch], 0.0, h, xtol=1e-15
                )
                y1 = linalg.expm(jm * tc) @ y
                y1[switch] = 0.0
                t += tc
                y = y1
                break
            y, t = y1, t + h
        else:  # no return to the plane: the rate of this piece along its flow
            return math.log(np.linalg.norm(y)) / t
        g = np.linalg.norm(y)
        if crossing >= turns:
            log_gain += math.log(g)
            time += t
            counted += 1
        x = y / g
    return log_gain / time


def _ring_distance(c, a, d, speed, k_psi, dmin, rc):
    """r* and its D = d g(r*) (S6 with D in place of d, solved for r*); inf if no ring."""

    def urgency(r):
        return (dmin - r) / (r - rc) if r < dmin else 0.0

    def r_of(dd):
        w = c + a + dd
        theta = (c + dd) * math.pi / (2.0 * (c + 2.0 * a + dd))
        if c <= dd:
            return math.inf
        return 4.0 * speed * w * math.sin(theta) / (k_psi * math.pi * (c - dd))

    r0 = r_of(0.0)
    if d <= 0 or r0 >= dmin:
        return r0, 0.0
    from scipy import optimize

    def gap(r):  # rises from -inf (near R_c, or where d g >= c) to dmin - r0 > 0: one root
        rr = r_of(d * urgency(r))
        return r - rr if math.isfinite(rr) else -1e300

    r = optimize.brentq(gap, rc * (1.0 + 1e-15) + 1e-300, dmin, xtol=1e-14, rtol=1e-15)
    return r, d * urgency(r)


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
    collision_radius: float = 5.0,
) -> PairAnalysis:
    """Closed-form ring equilibrium and eigenvalues of two members (docs/stability.md §2, S1–S16).

    With c = cohesion + following (for two members both steer along the line of sight),
    a = alliance, the dispersion rule's urgency g(r) = (d_min - r)/(r - R_c) for r < d_min (its
    gain, rules/dispersion.py; 0 beyond d_min), D = d g(r*) and W = c + a + D:

    - equilibrium: theta* = (c + D) pi / (2 (c + 2a + D)), omega = k_psi pi (D - c) / (2 W),
      r* = 4 V W sin(theta*) / (k_psi pi (c - D)), solved for r* (D depends on it; one root);
      at the ring the pair's relative velocity is across the line of sight, so the look-ahead
      time t_c is 0 and the predicted distance is r*;
    - horizontal, in (dr, sigma = dtheta_1 + dtheta_2, delta = dtheta_1 - dtheta_2):
      J = [[0, V s, 0], [k rho_s - 4 V s / r*^2, -k (c + D)/W + k D/W [closing], 2 V q / r*],
      [k rho_d, 0, -k (c + 2a + D)/W]], s = sin theta*, q = cos theta*,
      rho_s = D' (pi - 2 omega/k)/W, rho_d = D' (pi - 2 theta*)/W, D' = d g'(r*);
      the bracket is the look-ahead, present only while the pair closes (sigma < 0);
    - vertical (3-D): mu = -k_gamma (c + D)/W and the roots of
      mu^2 + k_gamma ((c + D + 2a)/W) mu + 2 V k_gamma (c - D) / (W r*) = 0.

    The returned ``conditions`` say whether the ring exists as the simulator flies it (unsaturated,
    inside the detection distance, outside the collision radius). Units: m, m/s, 1/s.
    """
    c, a, dw = cohesion + following, alliance, dispersion
    if c <= 0:
        raise ValueError("the ring needs cohesion + following > 0")
    rc, dmin, k = collision_radius, min_interval, k_psi
    r, big_d = _ring_distance(c, a, dw, speed, k, dmin, rc)
    active = big_d > 0
    w = c + a + big_d
    theta = (c + big_d) * math.pi / (2.0 * (c + 2.0 * a + big_d))
    omega = k * math.pi * (big_d - c) / (2.0 * w)
    s, q = math.sin(theta), math.cos(theta)
    alpha = a / w
    if math.isfinite(r):
        d_slope = -dw * (dmin - rc) / (r - rc) ** 2 if active else 0.0
        rho_s = d_slope * (math.pi - 2.0 * omega / k) / w
        rho_d = d_slope * (math.pi - 2.0 * theta) / w
        j_open = np.array(
            [
                [0.0, speed * s, 0.0],
                [k * rho_s - 4.0 * speed * s / r**2, -k * (c + big_d) / w, 2.0 * speed * q / r],
                [k * rho_d, 0.0, -k * (1.0 + alpha)],
            ]
        )
        j_close = j_open.copy()
        j_close[1, 1] += k * big_d / w
        horizontal = _sorted(np.linalg.eigvals(j_open))
        closing = _sorted(np.linalg.eigvals(j_close))
    else:
        j_open = j_close = np.full((3, 3), np.nan)
        horizontal = closing = np.full(3, np.nan, complex)
    vertical = np.empty(0, complex)
    if not planar:
        vertical = np.concatenate(
            [
                _quadratic_roots(
                    k_gamma * (c + big_d + 2.0 * a) / w,
                    2.0 * speed * k_gamma * (c - big_d) / (w * r),
                ),
                [complex(-k_gamma * (c + big_d) / w)],
            ]
        )
    conditions = {
        "cohesion beats dispersion": (
            c > big_d,
            f"c = {c:g} > D = d g(r*) = {big_d:.4g} (active dispersion)",
        ),
        "outside the collision radius": (r > rc, f"r* = {r:.4g} m > R_c = {rc:g} m"),
        "turn rate unsaturated": (
            abs(omega) < psi_rate_max,
            f"|omega| = {abs(omega):.4g} < psi_rate_max = {psi_rate_max:.4g} rad/s",
        ),
        "in detection range": (r < detection, f"r* = {r:.4g} m < D = {detection:g} m"),
    }
    g = big_d / dw if active else 0.0
    return PairAnalysis(
        theta, r, omega, active, g, horizontal, closing, (j_open, j_close), vertical, conditions
    )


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
