"""Stability of the swarm by eigenvalues: the seed's §4.3 (eqs 47–71), rebuilt for the model as
implemented and checked against the simulator.

Two halves (the derivation is written out in ``docs/stability.md``):

- **Closed forms.** :func:`pair_analysis` gives the relative equilibrium of two members (a ring: both
  on one circle, turning at one rate) and its eigenvalues as functions of V, k_psi, k_gamma, the
  distance and the weights. :func:`ring_analysis` gives the n-member result: the seed's virtual-member
  (centroid) reduction, and the exact spectrum of the regular ring under cohesion.
- **Numbers from the simulator.** :func:`vector_field` is the closed-loop dynamics that
  :func:`swarmguard.simulate.step` integrates (its rule, blend and saturated-rate stages, called as
  they are). :func:`find_equilibrium` solves for a relative equilibrium (a rigid rotation plus
  translation of the whole swarm), :func:`jacobian` differentiates the co-moving field by central
  differences and :func:`analyse` reduces it by the symmetry modes (translation, common rotation),
  classifies the rest and gives a verdict.

State vectors are flat: planar ``[x (N), y (N), psi (N)]``; 3-D ``[x, y, z, psi, gamma]`` (m, rad).
Rates are per second. Eigenvalues are in 1/s (continuous time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import linalg, optimize, signal

from .kinematics import unit_velocity, wrap_angle
from .params import FlightParams
from .scenario import Scenario, ScenarioError, build, parse_scenario
from .simulate import step
from .state import SwarmState

__all__ = [
    "ANALYSED_RULES",
    "SWEEP_KEYS",
    "VERDICTS",
    "Equilibrium",
    "PairAnalysis",
    "RingAnalysis",
    "StabilityCase",
    "StabilityResult",
    "analyse",
    "case",
    "case_from_scenario",
    "comoving_field",
    "eigenvalue_figure",
    "find_equilibrium",
    "fit_rate",
    "guess",
    "jacobian",
    "pair_analysis",
    "parse_sweep",
    "report_lines",
    "ring_analysis",
    "save_eigenvalue_figure",
    "save_sweep_figure",
    "simulated_decay",
    "stability",
    "summary",
    "sweep",
    "sweep_figure",
    "sweep_lines",
    "symmetry_basis",
    "vector_field",
]

#: the rules the analysis keeps; homing and evasion break the symmetry (a goal, a threat) and are
#: set aside (their weights are set to 0, with a note)
ANALYSED_RULES = ("cohesion", "following", "dispersion", "alliance")
_SET_ASIDE = ("homing", "evasion")

#: verdicts, from the reduced eigenvalues (or why there are none)
VERDICTS = ("stable", "marginal", "unstable", "non-smooth", "no equilibrium")


# --------------------------------------------------------------------------------------------
# closed forms (docs/stability.md §2–§3)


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


# --------------------------------------------------------------------------------------------
# the simulator's dynamics


@dataclass(frozen=True, eq=False)
class StabilityCase:
    """One swarm of identical members, as the simulator flies it, ready to be analysed.

    Attributes:
        scenario: the validated one-swarm scenario the case was built from (homing and evasion
            weights 0, no route, no mechanism, no safety filter).
        template: a :class:`SwarmState` to write trial states into.
        params: the simulator's :class:`FlightParams`.
        notes: what was set aside to make the case (one line each).
    """

    scenario: Scenario
    template: SwarmState
    params: FlightParams
    notes: tuple = ()

    @property
    def n(self) -> int:
        return self.template.n

    @property
    def planar(self) -> bool:
        return bool(self.params.planar)

    @property
    def speed(self) -> float:
        return float(self.template.speed[0])

    @property
    def k_psi(self) -> float:
        return float(self.params.k_psi[0])

    @property
    def k_gamma(self) -> float:
        return float(self.params.k_gamma[0])

    def weight(self, rule: str) -> float:
        return float(self.params.weight(rule)[0])

    def pair(self) -> PairAnalysis:
        """:func:`pair_analysis` with this case's parameters."""
        p = self.params
        return pair_analysis(
            self.speed, self.k_psi, self.k_gamma, self.weight("cohesion"),
            self.weight("following"), self.weight("alliance"), self.weight("dispersion"),
            float(p.min_interval[0]), float(p.detection[0]), float(p.psi_rate_max[0]),
            self.planar,
        )  # fmt: skip

    def pack(self, state: SwarmState) -> np.ndarray:
        """Flat state vector of ``state`` (see the module docstring)."""
        if self.planar:
            return np.concatenate([state.pos[:, 0], state.pos[:, 1], state.psi])
        return np.concatenate([state.pos.T.ravel(), state.psi, state.gamma])

    def unpack(self, x: np.ndarray) -> SwarmState:
        """The template with the positions and angles of ``x``."""
        n = self.n
        pos = self.template.pos.copy()
        if self.planar:
            pos[:, 0], pos[:, 1] = x[:n], x[n : 2 * n]
            return self.template.evolve(pos=pos, psi=np.asarray(x[2 * n :], float).copy())
        pos[:] = x[: 3 * n].reshape(3, n).T
        return self.template.evolve(
            pos=pos, psi=np.asarray(x[3 * n : 4 * n], float).copy(), gamma=x[4 * n :].copy()
        )

    @property
    def dim(self) -> int:
        return (3 if self.planar else 5) * self.n


def case_from_scenario(
    sc: Scenario, swarm: int = 0, count: int | None = None, max_neighbors: int | None = None
) -> StabilityCase:
    """The case of one swarm of a scenario (its airframe, distances, weights and N).

    The analysis is of the swarm's own relative motion, so what breaks its symmetry is set aside:
    the route and homing (a goal), evasion, the mechanisms and the safety filter (threats), the
    other swarms and the intruders. Each thing set aside is listed in ``notes``.
    """
    if not 0 <= swarm < len(sc.swarms):
        raise ScenarioError("--swarm", swarm, f"a swarm index in 0..{len(sc.swarms) - 1}")
    raw = sc.model_dump(exclude={"defaults"})
    s = raw["swarms"][swarm]
    notes = []
    for rule in _SET_ASIDE:
        if s["weights"][rule] > 0:
            notes.append(f"{rule} weight {s['weights'][rule]:g} set aside (breaks the symmetry)")
            s["weights"][rule] = 0.0
    if s["waypoints"]:
        notes.append(f"route of {len(s['waypoints'])} waypoint(s) set aside")
    if s["mechanism"] != "none" or s.get("safety", "off") != "off":
        notes.append("evasion mechanism and safety filter set aside (no threat)")
    if len(sc.swarms) > 1 or sc.intruders:
        notes.append(f"analysing swarm {s['name']!r} alone")
    s.update(waypoints=[], mechanism="none", safety="off", heading_spread_deg=0.0)
    if count is not None:
        s["count"] = int(count)
    raw["swarms"] = [s]
    raw["intruders"] = []
    if "controller" in raw:
        raw["controller"] = "rules"
    if max_neighbors is not None:
        raw["simulation"]["max_neighbors"] = int(max_neighbors)
    one = parse_scenario(raw, sc.name)
    state, params = build(one)
    if state.n < 2:
        raise ScenarioError("count", state.n, "a swarm of at least 2 members")
    if all(params.weight(r)[0] == 0 for r in ANALYSED_RULES):
        raise ScenarioError(
            "weights", {r: 0 for r in ANALYSED_RULES}, "a positive weight for one of them"
        )
    return StabilityCase(one, state.evolve(waypoint=np.full(state.n, -1)), params, tuple(notes))


def case(
    n: int = 2,
    speed: float = 20.0,
    k_psi: float = 1.0,
    k_gamma: float = 1.0,
    weights: dict | None = None,
    min_interval: float = 60.0,
    detection: float = 500.0,
    planar: bool = True,
    min_turn_radius: float = 30.0,
    max_neighbors: int | None = None,
    dt: float = 0.05,
    seed: int = 0,
    uav: dict | None = None,
) -> StabilityCase:
    """A case from parameters (weights default to cohesion 1, the other rules 0).

    ``uav`` holds further keys of the scenario's ``uav`` table (e.g. ``max_roll_deg``).

    ``max_neighbors`` defaults to ``n - 1`` (every member senses every other). The other
    distances of the scenario are placed between ``min_interval`` and ``detection``.
    """
    w = {"cohesion": 1.0, "following": 0.0, "homing": 0.0, "dispersion": 0.0, "alliance": 0.0}
    w.update(weights or {})
    rc = min(5.0, 0.5 * min_interval)
    span = detection - min_interval
    raw = {
        "name": "stability",
        "simulation": {
            "dt": dt, "seed": seed, "planar": planar, "duration": max(1.0, dt),
            "record_interval": dt, "max_neighbors": max(1, max_neighbors or n - 1),
        },
        "swarms": [{
            "count": n, "spread": 10.0 * rc * (n + 1),
            "uav": {"speed": speed, "k_psi": k_psi, "k_gamma": k_gamma,
                    "min_turn_radius": min_turn_radius, **(uav or {})},
            "distances": {
                "detection": detection, "extended": min_interval + 0.75 * span,
                "evasion": min_interval + 0.5 * span, "min_interval": min_interval,
                "expanded_interval": min_interval + 0.25 * span, "collision_radius": rc,
            },
            "weights": {**w, "evasion": 0.0},
        }],
    }  # fmt: skip
    return case_from_scenario(parse_scenario(raw, "stability"))


def vector_field(c: StabilityCase, x: np.ndarray) -> np.ndarray:
    """The closed-loop rates dx/dt the simulator integrates, at state ``x`` ``[dim]``.

    Position rates are eqs (1)–(3), ``V u(psi, gamma)`` (kinematics.unit_velocity). The angular
    rates are the ones :func:`swarmguard.simulate.step` applies: its sense -> rules -> blend (8)–(9)
    -> saturated proportional control (6)–(7) stages, read off one step as
    ``wrap(psi+ - psi) / dt`` and ``(gamma+ - gamma) / dt`` (exact: the step adds rate * dt).
    """
    s = c.unpack(x)
    new = step(s, c.params)
    dt = c.params.dt
    rp = wrap_angle(new.psi - s.psi) / dt
    u = unit_velocity(s.psi, s.gamma) * s.speed[:, None]
    if c.planar:
        return np.concatenate([u[:, 0], u[:, 1], rp])
    rg = (new.gamma - s.gamma) / dt
    return np.concatenate([u.T.ravel(), rp, rg])


def _positions(c: StabilityCase, x: np.ndarray) -> np.ndarray:
    n = c.n
    return x[: (2 if c.planar else 3) * n].reshape(-1, n).T


def comoving_field(c: StabilityCase, x: np.ndarray, omega: float) -> np.ndarray:
    """The rates seen from a frame that moves with the swarm's centroid and turns at ``omega``.

    ``g = f(x) - [v_mean + omega z × (p - c)] - [omega for psi]``: zero at a relative
    equilibrium (the whole swarm translating and turning rigidly at ``omega`` [rad/s]).
    """
    f = vector_field(c, x)
    n = c.n
    p = _positions(c, x)
    dp = p - p.mean(axis=0)
    k = p.shape[1]
    g = f.copy()
    vel = f[: k * n].reshape(k, n).T
    vel = vel - vel.mean(axis=0)
    vel[:, 0] += omega * dp[:, 1]
    vel[:, 1] -= omega * dp[:, 0]
    g[: k * n] = vel.T.ravel()
    g[k * n : (k + 1) * n] -= omega
    return g


# --------------------------------------------------------------------------------------------
# equilibrium, Jacobian, reduction


@dataclass(frozen=True)
class Equilibrium:
    """A relative equilibrium found numerically.

    Attributes:
        x: ``[dim]`` state; omega: turn rate of the rigid motion [rad/s].
        residual: max |g(x)| of the co-moving field there (rad/s and m/s); converged: below tol.
    """

    x: np.ndarray
    omega: float
    residual: float
    converged: bool


def guess(c: StabilityCase, clockwise: bool = True) -> tuple[np.ndarray, float]:
    """A starting point for :func:`find_equilibrium`: the ring of the closed forms.

    Two members: the ring of :func:`pair_analysis` (saturated or not). More: a regular ring, each
    member heading along its tangent, whose radius is set by fixed-point iteration on the turn
    rate the simulator itself commands there (rho = V / |psi'|).
    """
    n, v = c.n, c.speed
    sgn = 1.0 if clockwise else -1.0
    if c.weight("cohesion") + c.weight("following") <= 0:
        # nothing pulls the members together: a line abreast, flying one heading, outside d_min
        gap = 1.5 * float(c.params.min_interval[0])
        pos = np.c_[np.zeros(n), gap * (np.arange(n) - 0.5 * (n - 1))]
        pos = np.c_[pos, np.full(n, float(c.template.pos[0, 2]))]
        return _flat(c, pos, np.zeros(n)), 0.0
    if n == 2:
        pa = c.pair()
        w = max(abs(pa.omega), 1e-9)
        wmax = float(c.params.psi_rate_max[0])
        theta, r = pa.theta, pa.distance
        if not math.isfinite(r) or w > wmax:  # saturated: radius from the turn-rate limit
            w = min(w, wmax)
            r = 2.0 * v * math.sin(theta) / w
        r = min(r, 0.9 * float(c.params.detection[0]))  # a ring out of range is no ring
        phi = np.array([math.pi, 0.0])
        pos = 0.5 * r * np.c_[np.cos(phi), np.sin(phi)]
        psi = sgn * np.array([theta, -theta])
        omega = -sgn * w
    else:
        phi = 2.0 * math.pi * np.arange(n) / n
        rho = 2.0 * v / (c.k_psi * math.pi)
        for _ in range(30):
            pos = rho * np.c_[np.cos(phi), np.sin(phi)]
            psi = wrap_angle(phi - sgn * math.pi / 2.0)
            x = _flat(c, pos, psi)
            rate = float(np.mean(vector_field(c, x)[(2 if c.planar else 3) * n :][:n]))
            if abs(rate) < 1e-9:
                break
            rho = 0.5 * rho + 0.5 * v / abs(rate)
        omega = -sgn * v / rho
    pos = np.c_[pos, np.full(n, float(c.template.pos[0, 2]))]
    return _flat(c, pos, wrap_angle(psi)), omega


def _flat(c, pos, psi, gamma=None):
    n = c.n
    if c.planar:
        return np.concatenate([pos[:, 0], pos[:, 1], psi])
    z = pos[:, 2] if pos.shape[1] > 2 else np.full(n, float(c.template.pos[0, 2]))
    gamma = np.zeros(n) if gamma is None else gamma
    return np.concatenate([pos[:, 0], pos[:, 1], z, psi, gamma])


def find_equilibrium(
    c: StabilityCase, x0: np.ndarray, omega0: float, tol: float = 1e-9
) -> Equilibrium:
    """Solve g(x, omega) = 0 (:func:`comoving_field`) from ``(x0, omega0)``.

    Levenberg–Marquardt on (x, omega), with the symmetry fixed by gauge equations: the centroid
    stays at that of ``x0`` and the mean heading at that of ``x0``. Position residuals are divided
    by V so both kinds are in rad/s (tol applies to that scaled residual).
    """
    n, v = c.n, c.speed
    k = 2 if c.planar else 3
    p0 = _positions(c, x0).mean(axis=0)
    h0 = x0[k * n : (k + 1) * n].mean()
    scale = np.ones(c.dim)
    scale[: k * n] = 1.0 / v

    def residual(z):
        x, om = z[:-1], z[-1]
        g = comoving_field(c, x, om) * scale
        gauge = np.r_[(_positions(c, x).mean(axis=0) - p0) / v, x[k * n : (k + 1) * n].mean() - h0]
        return np.r_[g, gauge]

    z0 = np.r_[x0, omega0]
    sol = optimize.least_squares(residual, z0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    x, om = sol.x[:-1], float(sol.x[-1])
    x = x.copy()
    x[k * n : (k + 1) * n] = wrap_angle(x[k * n : (k + 1) * n])
    res = float(np.max(np.abs(comoving_field(c, x, om) * scale)))
    return Equilibrium(x, om, res, res < tol)


def _steps(c: StabilityCase, x: np.ndarray, rel: float) -> np.ndarray:
    p = _positions(c, x)
    size = max(1.0, float(np.max(np.linalg.norm(p - p.mean(axis=0), axis=1))))
    h = np.full(c.dim, rel)
    h[: p.shape[1] * c.n] = rel * size
    return h


def jacobian(
    c: StabilityCase, x: np.ndarray, omega: float, rel_step: float = 1e-5
) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference Jacobian ``[dim, dim]`` of :func:`comoving_field` at ``x``.

    Steps: ``rel_step`` rad for angles, ``rel_step`` times the swarm's radius for positions.
    Also returns ``kink`` ``[dim]``: the central differences of that column with the step and
    with half of it disagree by more than O(h^2) allows (a rule switched on or off, a rate hit
    its limit, a wrap or a neighbour ranking changed within the step): the field is not
    differentiable there.
    """
    h = _steps(c, x, rel_step)
    jac = np.empty((c.dim, c.dim))
    kink = np.zeros(c.dim, bool)
    for j in range(c.dim):
        cols = []
        for hj in (h[j], 0.5 * h[j]):
            e = np.zeros(c.dim)
            e[j] = hj
            cols.append(
                (comoving_field(c, x + e, omega) - comoving_field(c, x - e, omega)) / (2 * hj)
            )
        jac[:, j] = cols[0]
        # smooth: the two central differences agree to O(h^2); a switch within the step: O(1)
        kink[j] = bool(np.max(np.abs(cols[0] - cols[1])) > 1e-6 * (1.0 + np.max(np.abs(cols[0]))))
    return jac, kink


def symmetry_basis(c: StabilityCase, x: np.ndarray) -> tuple[np.ndarray, tuple]:
    """The symmetry modes at ``x``: ``[dim, S]`` columns and their names.

    Translation along x, y (and z in 3-D), and the common rotation about the vertical axis
    (positions turned about the centroid, every heading shifted by the same angle). At a relative
    equilibrium every one of them is a null vector of the co-moving Jacobian.
    """
    n = c.n
    k = 2 if c.planar else 3
    p = _positions(c, x)
    dp = p - p.mean(axis=0)
    cols, names = [], []
    for a, name in enumerate("xyz"[:k]):
        t = np.zeros(c.dim)
        t[a * n : (a + 1) * n] = 1.0
        cols.append(t)
        names.append(f"translation {name}")
    rot = np.zeros(c.dim)
    rot[:n], rot[n : 2 * n] = -dp[:, 1], dp[:, 0]
    rot[k * n : (k + 1) * n] = 1.0
    cols.append(rot)
    names.append("rotation")
    return np.stack(cols, axis=1), tuple(names)


@dataclass(frozen=True)
class StabilityResult:
    """What :func:`analyse` found.

    Attributes:
        equilibrium: the relative equilibrium.
        eigenvalues: ``[dim - S]`` of the reduced Jacobian (symmetry modes removed) [1/s], sorted
            by real part, largest first.
        kinds: for each, ``"decaying"``, ``"growing"``, ``"centre"`` (|Re| within tol, Im not)
            or ``"neutral"`` (zero, but not a symmetry).
        symmetry: names of the modes set apart; symmetry_residual: ``[S]`` |J s| / |s|, each
            should be ~0 (the check that they are null modes).
        verdict: one of :data:`VERDICTS`; decay_rate: -max Re over the reduced eigenvalues [1/s].
        kinks: state components at which the field is not differentiable (see :func:`jacobian`).
        saturated: members whose turn rate sits at its limit at the equilibrium.
        margins: distance from the nearest switching surfaces: {"dispersion (d_min)": m, ...}.
        jacobian: the full ``[dim, dim]`` co-moving Jacobian.
    """

    equilibrium: Equilibrium
    eigenvalues: np.ndarray
    kinds: tuple
    symmetry: tuple
    symmetry_residual: np.ndarray
    verdict: str
    decay_rate: float
    kinks: tuple = ()
    saturated: tuple = ()
    margins: dict = field(default_factory=dict)
    jacobian: np.ndarray | None = None
    notes: tuple = ()

    def rows(self) -> list[dict]:
        """The eigenvalue table: one row per mode, symmetry modes first."""
        out = [
            {"mode": name, "real": 0.0, "imag": 0.0, "kind": f"symmetry (|Js| = {r:.1e})"}
            for name, r in zip(self.symmetry, self.symmetry_residual, strict=True)
        ]
        for i, (mu, kind) in enumerate(zip(self.eigenvalues, self.kinds, strict=True)):
            out.append({"mode": f"{i + 1}", "real": mu.real, "imag": mu.imag, "kind": kind})
        if not self.equilibrium.converged:
            out = [{"mode": "-", "real": math.nan, "imag": math.nan, "kind": self.verdict}]
        return out


def _margins(c: StabilityCase, x: np.ndarray) -> dict:
    p = _positions(c, x)
    n = c.n
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)[np.triu_indices(n, 1)]
    out = {
        "dispersion (d_min)": float(np.min(np.abs(d - c.params.min_interval[0]))),
        "detection": float(c.params.detection[0] - d.max()),
    }
    k = int(c.params.max_neighbors)
    if n - 1 > k:
        full = np.sort(np.linalg.norm(p[:, None] - p[None], axis=-1), axis=1)
        out["neighbour ranking (k-th vs next)"] = float(np.min(full[:, k + 1] - full[:, k]))
    return out


def analyse(
    c: StabilityCase,
    eq: Equilibrium | None = None,
    tol: float = 1e-6,
    rel_step: float = 1e-5,
) -> StabilityResult:
    """Eigenvalues of the simulator's dynamics at a relative equilibrium, and a verdict.

    The Jacobian J of the co-moving field is reduced by the symmetry modes S
    (:func:`symmetry_basis`): with Q an orthonormal basis of S's complement, the reduced Jacobian
    is Q^T J Q, whose eigenvalues are J's with the symmetry zeros removed (J S = 0 makes J block
    triangular in the basis [S, Q]). An eigenvalue is zero when |mu| <= tol * max(1, max |mu|).

    Verdict: ``unstable`` if any Re mu > tol, ``marginal`` if the largest is within tol of 0,
    ``stable`` otherwise; ``non-smooth`` if the field has a kink at the equilibrium (the linear
    analysis does not apply: see docs/stability.md §4.3); ``no equilibrium`` if none was found.
    """
    if eq is None:
        eq = find_equilibrium(c, *guess(c))
    notes = list(c.notes)
    if not eq.converged:
        return StabilityResult(
            eq, np.empty(0, complex), (), (), np.empty(0), "no equilibrium", math.nan,
            notes=(*notes, f"no relative equilibrium found (residual {eq.residual:.2e})"),
        )  # fmt: skip
    jac, kink = jacobian(c, eq.x, eq.omega, rel_step)
    s, names = symmetry_basis(c, eq.x)
    sres = np.linalg.norm(jac @ s, axis=0) / np.linalg.norm(s, axis=0)
    q = linalg.null_space(s.T)
    mu = np.linalg.eigvals(q.T @ jac @ q)
    mu = mu[np.lexsort((-mu.imag, -mu.real))]
    zero = tol * max(1.0, float(np.max(np.abs(mu))))
    kinds = tuple(
        "neutral"
        if abs(m) <= zero
        else "centre"
        if abs(m.real) <= zero
        else "growing"
        if m.real > 0
        else "decaying"
        for m in mu
    )
    lead = float(mu.real.max())
    verdict = "unstable" if lead > zero else "marginal" if lead >= -zero else "stable"
    names_k = [*("xyz"[: (2 if c.planar else 3)]), "psi", *([] if c.planar else ["gamma"])]
    kinks = tuple(f"{names_k[j // c.n]}[{j % c.n}]" for j in np.flatnonzero(kink))
    if kinks:
        verdict = "non-smooth"
        notes.append("the field is not differentiable at the equilibrium: " + ", ".join(kinks))
    rates = vector_field(c, eq.x)[(2 if c.planar else 3) * c.n :][: c.n]
    sat = tuple(
        int(i) for i in np.flatnonzero(np.abs(rates) >= c.params.psi_rate_max * (1 - 1e-12))
    )
    p = _positions(c, eq.x)
    dist = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.diag(np.full(c.n, np.inf))
    if np.any(dist.min(axis=1) >= c.params.detection):
        notes.append("some members sense no other member: nothing couples them (neutral modes)")
    if sat:
        notes.append(f"turn rate saturated for members {list(sat)} (|psi'| = psi_rate_max)")
    return StabilityResult(
        eq, mu, kinds, names, sres, verdict, -lead, kinks, sat, _margins(c, eq.x), jac, tuple(notes)
    )


def stability(c: StabilityCase, clockwise: bool = True, settle: float = 0.0) -> StabilityResult:
    """Guess, solve and analyse in one call.

    With ``settle`` > 0 [s] the guess is first flown that long by the simulator (so the solver
    starts from where the simulator goes), and the turn rate estimated from the flight.
    """
    x0, om0 = guess(c, clockwise)
    if settle > 0:
        x0, om0 = _settle(c, x0, settle)
    eq = find_equilibrium(c, x0, om0)
    if eq.converged:
        return analyse(c, eq)
    x1, om1 = _settle(c, x0, 120.0)
    eq2 = find_equilibrium(c, x1, om1)
    if eq2.converged:
        return analyse(c, eq2)
    res = analyse(c, eq2 if eq2.residual < eq.residual else eq)
    verdict, note = _diagnose(c, x1)
    return replace(res, verdict=verdict, notes=(*res.notes, note))


def _diagnose(c: StabilityCase, x0: np.ndarray, duration: float = 30.0) -> tuple[str, str]:
    """Where the simulator goes when no smooth equilibrium exists: fly ``duration`` s from ``x0``
    and say whether the nearest-member distances straddle d_min (the dispersion switch)."""
    s = c.unpack(x0)
    dmin = float(c.params.min_interval[0])
    near, rate = [], []
    for _ in range(round(duration / c.params.dt)):
        new = step(s, c.params)
        d = np.linalg.norm(s.pos[:, None] - s.pos[None], axis=-1)
        d[np.diag_indices(c.n)] = np.inf
        near.append(d.min(axis=1))
        rate.append(np.abs(wrap_angle(new.psi - s.psi)) / c.params.dt)
        s = new
    near, rate = np.asarray(near), np.asarray(rate)
    lo, hi = float(near.min()), float(near.max())
    what = (
        f"the simulator keeps moving: nearest-member distance {lo:.1f}-{hi:.1f} m, "
        f"mean |psi'| {rate.mean():.3f} rad/s over {duration:g} s"
    )
    if lo <= dmin <= hi:
        return "non-smooth", (
            f"no smooth equilibrium: {what}, across the dispersion switch d_min = {dmin:g} m "
            "(rule on/off: a sliding motion the linear analysis does not cover)"
        )
    return "no equilibrium", f"no relative equilibrium: {what}"


def _settle(c: StabilityCase, x0: np.ndarray, duration: float) -> tuple[np.ndarray, float]:
    s = c.unpack(x0)
    n_steps = max(1, round(duration / c.params.dt))
    for _ in range(n_steps):
        s = step(s, c.params)
    new = step(s, c.params)
    om = float(np.mean(wrap_angle(new.psi - s.psi))) / c.params.dt
    return c.pack(s), om


# --------------------------------------------------------------------------------------------
# the simulator bears it out


def _align(c: StabilityCase, x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``x`` moved by the rigid motion (translation, rotation about z) that best matches ``ref``,
    minus ``ref``: the deviation from the equilibrium's orbit (positions divided by the size)."""
    n = c.n
    k = 2 if c.planar else 3
    p, q = _positions(c, x), _positions(c, ref)
    dp, dq = p - p.mean(axis=0), q - q.mean(axis=0)
    size = max(1.0, float(np.max(np.linalg.norm(dq, axis=1))))
    cross = np.sum(dp[:, 0] * dq[:, 1] - dp[:, 1] * dq[:, 0])
    dot = np.sum(dp[:, 0] * dq[:, 0] + dp[:, 1] * dq[:, 1])
    hp, hq = x[k * n : (k + 1) * n], ref[k * n : (k + 1) * n]
    # rotation angle: positions and headings both (headings weighted as one radius)
    a = math.atan2(
        cross / size**2 + np.sum(np.sin(hq - hp)), dot / size**2 + np.sum(np.cos(hq - hp))
    )
    ca, sa = math.cos(a), math.sin(a)
    rp = dp.copy()
    rp[:, 0], rp[:, 1] = ca * dp[:, 0] - sa * dp[:, 1], sa * dp[:, 0] + ca * dp[:, 1]
    dev = [(rp - dq).T.ravel() / size, wrap_angle(hp + a - hq)]
    if not c.planar:
        dev.append(x[4 * n :] - ref[4 * n :])
    return np.concatenate(dev)


def simulated_decay(
    c: StabilityCase,
    eq: Equilibrium,
    amplitude: float = 1e-4,
    duration: float = 60.0,
    seed: int = 0,
    start: float = 0.25,
) -> tuple[float, np.ndarray, np.ndarray]:
    """Fly a small random perturbation of ``eq`` with :func:`swarmguard.simulate.step` and fit its
    exponential rate.

    The deviation is measured from the unperturbed run started at ``eq`` (so the small offset
    between the continuous equilibrium and the discrete step's own one cancels), after the rigid
    motion that best matches the two is removed (:func:`_align`: the symmetry modes). The rate is
    the slope of log|deviation| over [start·duration, duration], fitted through the local
    maxima when it oscillates. Returns ``(rate [1/s], t [s], deviation)``; a positive rate grows.
    """
    rng = np.random.default_rng(seed)
    s_basis, _ = symmetry_basis(c, eq.x)
    q = linalg.null_space(s_basis.T)
    v = q @ rng.standard_normal(q.shape[1])
    v /= np.linalg.norm(v)
    h = _steps(c, eq.x, 1.0)
    s, ref = c.unpack(eq.x + amplitude * v * h), c.unpack(eq.x)
    n_steps = round(duration / c.params.dt)
    t = np.arange(n_steps + 1) * c.params.dt
    dev = np.empty(n_steps + 1)
    for i in range(n_steps + 1):
        dev[i] = np.linalg.norm(_align(c, c.pack(s), c.pack(ref)))
        if i < n_steps:
            s, ref = step(s, c.params), step(ref, c.params)
    rate = fit_rate(t, dev, start)
    return rate, t, dev


def fit_rate(t: np.ndarray, dev: np.ndarray, start: float = 0.25) -> float:
    """Slope of log(dev) against t over the window from ``start`` (fraction of the run) on, through
    the local maxima when there are at least three, else through every sample."""
    keep = t >= start * t[-1]
    tt, ll = t[keep], np.log(np.maximum(dev[keep], 1e-300))
    peaks = signal.argrelmax(ll)[0]
    if peaks.size >= 3:
        tt, ll = tt[peaks], ll[peaks]
    return float(np.polyfit(tt, ll, 1)[0])


# --------------------------------------------------------------------------------------------
# sweeps and figures


SWEEP_KEYS = (*ANALYSED_RULES, "k_psi", "k_gamma", "speed", "min_interval")


def parse_sweep(text: str) -> tuple[str, np.ndarray]:
    """``"cohesion=0:3:31"`` -> ("cohesion", 31 values from 0 to 3); raises ScenarioError."""
    expected = f"KEY=START:STOP:COUNT with KEY one of {', '.join(SWEEP_KEYS)} and COUNT >= 2"
    try:
        key, rng = text.split("=", 1)
        a, b, m = rng.split(":")
        a, b, m = float(a), float(b), int(m)
    except ValueError:
        raise ScenarioError("--sweep", text, expected) from None
    key = key.strip()
    if key not in SWEEP_KEYS or m < 2 or not (math.isfinite(a) and math.isfinite(b)):
        raise ScenarioError("--sweep", text, expected)
    if key in ANALYSED_RULES and min(a, b) < 0:
        raise ScenarioError("--sweep", text, "weights >= 0")
    if key not in ANALYSED_RULES and min(a, b) <= 0:
        raise ScenarioError("--sweep", text, f"{key} > 0")
    return key, np.linspace(a, b, m)


def _with(sc: Scenario, swarm: int, key: str, value: float) -> Scenario:
    raw = sc.model_dump(exclude={"defaults"})
    s = raw["swarms"][swarm]
    if key in ANALYSED_RULES:
        s["weights"][key] = float(value)
    elif key == "min_interval":
        s["distances"]["min_interval"] = float(value)
    else:
        s["uav"][key] = float(value)
    return parse_scenario(raw, sc.name)


def sweep(
    sc: Scenario,
    key: str,
    values: np.ndarray,
    swarm: int = 0,
    count: int | None = None,
    progress=None,
) -> list[dict]:
    """The largest real part (and verdict) as one parameter of a scenario's swarm varies.

    Returns one row per value: ``{key, max_real, decay_rate, verdict, distance}``; ``max_real`` is
    NaN where there is no smooth equilibrium (the verdict says why).
    """
    rows = []
    for i, val in enumerate(values):
        c = case_from_scenario(_with(sc, swarm, key, val), swarm, count)
        if all(c.weight(r) == 0 for r in ANALYSED_RULES):
            res = None
        else:
            res = stability(c)
        if res is None or res.verdict in ("no equilibrium",):
            row = {key: float(val), "max_real": math.nan, "decay_rate": math.nan}
            row["verdict"] = "no equilibrium"
            row["size_m"] = math.nan
        else:
            lead = -res.decay_rate
            smooth = res.verdict != "non-smooth"
            row = {
                key: float(val),
                "max_real": lead if smooth else math.nan,
                "decay_rate": res.decay_rate if smooth else math.nan,
                "verdict": res.verdict,
                "size_m": _size(c, res.equilibrium.x),
            }
        rows.append(row)
        if progress is not None:
            progress(i + 1, len(values))
    return rows


def _size(c: StabilityCase, x: np.ndarray) -> float:
    p = _positions(c, x)
    return float(np.max(np.linalg.norm(p - p.mean(axis=0), axis=1)))


def eigenvalue_figure(result: StabilityResult, title: str = ""):
    """The reduced eigenvalues in the complex plane (symmetry zeros drawn apart, as open rings)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 4.5), constrained_layout=True)
    mu = result.eigenvalues
    colours = {"decaying": "tab:blue", "growing": "tab:red", "centre": "tab:orange",
               "neutral": "tab:gray"}  # fmt: skip
    for kind, col in colours.items():
        sel = np.array([k == kind for k in result.kinds], bool)
        if sel.any():
            ax.plot(mu.real[sel], mu.imag[sel], "x", color=col, ms=8, mew=1.8, label=kind)
    if result.symmetry:
        ax.plot([0], [0], "o", mfc="none", mec="k", ms=12,
                label=f"symmetry ({len(result.symmetry)}, set apart)")  # fmt: skip
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axhline(0.0, color="k", lw=0.5, alpha=0.5)
    ax.set_xlabel("Re μ [1/s]")
    ax.set_ylabel("Im μ [1/s]")
    ax.set_title(title or f"{result.verdict}; slowest decay rate {result.decay_rate:.4g} 1/s")
    if not result.equilibrium.converged:
        ax.text(0.5, 0.5, result.verdict, transform=ax.transAxes, ha="center", va="center")
    else:
        ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    return fig


def sweep_figure(rows: list[dict], key: str, title: str = ""):
    """Largest real part against the swept parameter; values without a smooth equilibrium are
    marked along the axis by their verdict."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.0), constrained_layout=True)
    x = np.array([r[key] for r in rows])
    y = np.array([r["max_real"] for r in rows])
    ax.plot(x, y, "o-", color="tab:blue", ms=4, label="max Re μ (symmetry modes set apart)")
    marks = {"non-smooth": ("tab:orange", "s"), "no equilibrium": ("tab:red", "x")}
    for verdict, (col, m) in marks.items():
        sel = np.array([r["verdict"] == verdict for r in rows])
        if sel.any():
            ax.plot(x[sel], np.zeros(sel.sum()), m, color=col, label=verdict)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel(key)
    ax.set_ylabel("largest real part [1/s]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


# --------------------------------------------------------------------------------------------
# what the command prints and writes


def summary(c: StabilityCase, res: StabilityResult) -> dict:
    """JSON-ready record of one analysis: the case, the equilibrium, the verdict."""
    eq = res.equilibrium
    out = {
        "n": c.n,
        "planar": c.planar,
        "speed_m_s": c.speed,
        "k_psi": c.k_psi,
        "k_gamma": c.k_gamma,
        "weights": {r: c.weight(r) for r in ANALYSED_RULES},
        "min_interval_m": float(c.params.min_interval[0]),
        "verdict": res.verdict,
        "slowest_decay_rate_1_s": res.decay_rate,
        "equilibrium": {
            "turn_rate_rad_s": eq.omega,
            "size_m": _size(c, eq.x),
            "residual": eq.residual,
            "converged": eq.converged,
        },
        "symmetry_modes": list(res.symmetry),
        "margins_m": res.margins,
        "notes": list(res.notes),
    }
    if c.n == 2 and c.weight("cohesion") + c.weight("following") > 0:
        pa = c.pair()
        out["closed_form"] = {
            "valid": pa.valid,
            "distance_m": pa.distance,
            "eigenvalues": [[m.real, m.imag] for m in pa.eigenvalues],
            "conditions": {k: {"holds": ok, "text": t} for k, (ok, t) in pa.conditions.items()},
        }
    return out


def report_lines(c: StabilityCase, res: StabilityResult) -> list[str]:
    """The eigenvalue table, the slowest decay rate and the verdict, as printed by the command."""
    w = ", ".join(f"{r} {c.weight(r):g}" for r in ANALYSED_RULES)
    lines = [
        f"{c.n} members, V = {c.speed:g} m/s, k_psi = {c.k_psi:g}, k_gamma = {c.k_gamma:g} 1/s, "
        f"{'planar' if c.planar else '3-D'}; weights: {w}",
    ]
    eq = res.equilibrium
    if eq.converged:
        lines.append(
            f"relative equilibrium: turning at {eq.omega:+.4g} rad/s, radius {_size(c, eq.x):.4g} m"
            f" (residual {eq.residual:.1e})"
        )
        lines.append(f"  {'mode':<14} {'Re [1/s]':>12} {'Im [1/s]':>12}  kind")
        for row in res.rows():
            lines.append(
                f"  {row['mode']:<14} {row['real']:>12.6g} {row['imag']:>12.6g}  {row['kind']}"
            )
        lines.append(f"slowest decay rate: {res.decay_rate:.6g} 1/s")
        if res.decay_rate < 0:
            lines[-1] += f" (it grows: e-folding time {-1 / res.decay_rate:.3g} s)"
    lines.append(f"verdict: {res.verdict}")
    lines += [f"note: {n}" for n in res.notes]
    return lines


def sweep_lines(rows: list[dict], key: str) -> list[str]:
    """The sweep as a small table."""
    out = [f"  {key:>12} {'max Re [1/s]':>14}  verdict"]
    for r in rows:
        out.append(f"  {r[key]:>12.4g} {r['max_real']:>14.6g}  {r['verdict']}")
    return out


def save_eigenvalue_figure(folder, res: StabilityResult, name: str = "") -> list:
    """Write ``stability_eigenvalues.png`` into ``folder``."""
    from pathlib import Path

    import matplotlib.pyplot as plt

    path = Path(folder) / "stability_eigenvalues.png"
    fig = eigenvalue_figure(
        res, f"{name}: {res.verdict}, largest Re μ = {-res.decay_rate:.4g} 1/s" if name else ""
    )
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return [path]


def save_sweep_figure(folder, rows: list[dict], key: str, name: str = "") -> list:
    """Write ``stability_sweep.png`` into ``folder``."""
    from pathlib import Path

    import matplotlib.pyplot as plt

    path = Path(folder) / "stability_sweep.png"
    fig = sweep_figure(rows, key, f"{name}: largest real part against {key}")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return [path]
