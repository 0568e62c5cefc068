"""The numeric analysis of the simulator's own dynamics: a relative equilibrium (a rigid rotation
plus translation of the whole swarm), the Jacobian of the co-moving field by central differences,
its reduction by the symmetry modes (translation, common rotation), the verdict, and the check
against flight (:func:`simulated_decay`).

State vectors are those of :mod:`.dynamics`. Eigenvalues are in 1/s (continuous time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import linalg, optimize, signal

from ..kinematics import unit_velocity, wrap_angle
from ..simulate import step
from .dynamics import StabilityCase, _positions, _size, comoving_field, vector_field

__all__ = [
    "VERDICTS",
    "Equilibrium",
    "StabilityResult",
    "analyse",
    "find_equilibrium",
    "fit_rate",
    "guess",
    "jacobian",
    "lookahead_switches",
    "one_sided_jacobians",
    "simulated_decay",
    "stability",
    "symmetry_basis",
]

#: verdicts, from the reduced eigenvalues (or why there are none)
VERDICTS = ("stable", "marginal", "unstable", "non-smooth", "no equilibrium")

#: a flown rate [1/s] within this of 0 is "marginal" (piecewise-linear equilibria, docs §4.3)
FLOWN_TOL = 1e-3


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
    size = max(1.0, _size(c, x))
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


def lookahead_switches(c: StabilityCase, x: np.ndarray, rel: float = 1e-9) -> list:
    """The pairs (i, j) at which the dispersion look-ahead switches at ``x``: both within d_min
    (dispersion acts between them) and r.w = 0 to ``rel`` (the clip of t_c at 0, rules/
    dispersion.py). At any rigid relative equilibrium every pair has r.w = 0 (the relative
    velocity of a rigid rotation is across the line of sight), so every dispersing pair is one.
    """
    if c.weight("dispersion") <= 0:
        return []
    s = c.unpack(x)
    v = s.speed[:, None] * unit_velocity(s.psi, s.gamma)
    dmin = float(c.params.min_interval[0])
    out = []
    for i in range(c.n):
        for j in range(i + 1, c.n):
            r, w = s.pos[j] - s.pos[i], v[j] - v[i]
            nr, nw = np.linalg.norm(r), np.linalg.norm(w)
            if nr < dmin and nw > 0 and abs(r @ w) <= rel * nr * nw:
                out.append((i, j))
    return out


def _closing_sum(c: StabilityCase, x: np.ndarray, pairs: list) -> float:
    s = c.unpack(x)
    v = s.speed[:, None] * unit_velocity(s.psi, s.gamma)
    return float(sum((s.pos[j] - s.pos[i]) @ (v[j] - v[i]) for i, j in pairs))


def one_sided_jacobians(
    c: StabilityCase, x: np.ndarray, omega: float, pairs: list, rel_step: float = 1e-5
) -> tuple[np.ndarray, np.ndarray]:
    """The co-moving Jacobians on the two sides of the look-ahead switch at ``x``.

    S(x) = sum over ``pairs`` of r.w (the pairs' closing speed times distance): S > 0 opening
    (t_c = 0), S < 0 closing (t_c > 0). Each side's Jacobian is the central-difference one taken
    about a point moved off ``x`` along grad S (by a few steps, so the whole stencil is on that
    side), extrapolated back to ``x`` (Richardson, from two such offsets). Returns
    ``(J_open, J_close)``. With one pair (two members) the switch is one plane and these are the
    two linear pieces of the field; with more pairs they are the pieces the breathing mode (all
    pairs opening, all closing) flies through.
    """
    h = _steps(c, x, rel_step)
    grad = np.empty(c.dim)
    for j in range(c.dim):
        e = np.zeros(c.dim)
        e[j] = h[j]
        grad[j] = (_closing_sum(c, x + e, pairs) - _closing_sum(c, x - e, pairs)) / (2 * h[j])
    gy = h * grad  # in units of the steps
    unit = gy / np.linalg.norm(gy)
    kappa = 2.0 * np.max(np.abs(gy)) / np.linalg.norm(gy)
    out = []
    for side in (1.0, -1.0):
        js = []
        for m in (1.0, 2.0):
            js.append(jacobian(c, x + side * m * kappa * unit * h, omega, rel_step)[0])
        out.append(2.0 * js[0] - js[1])
    return out[0], out[1]


def _reduced(jac: np.ndarray, s: np.ndarray) -> np.ndarray:
    q = linalg.null_space(s.T)
    mu = np.linalg.eigvals(q.T @ jac @ q)
    return mu[np.lexsort((-mu.imag, -mu.real))]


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
        jacobian: the full ``[dim, dim]`` co-moving Jacobian (central differences; at a corner,
            the mean of the two sides).
        switches: the pairs at which the dispersion look-ahead switches (see :attr:`piecewise`).
        eigenvalues_closing: the reduced eigenvalues of the closing side (piecewise only).
        flown_rate: the exponential rate of a small perturbation flown by the simulator [1/s]
            (piecewise only; positive grows).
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
    switches: tuple = ()
    eigenvalues_closing: np.ndarray | None = None
    flown_rate: float = math.nan

    @property
    def piecewise(self) -> bool:
        """The field has a corner at the equilibrium (the dispersion look-ahead, docs §4.3):
        ``eigenvalues`` are the opening side's, ``eigenvalues_closing`` the closing side's, and
        the verdict and decay rate come from flight (``flown_rate``)."""
        return bool(self.switches)

    def rows(self) -> list[dict]:
        """The eigenvalue table: one row per mode, symmetry modes first."""
        out = [
            {"mode": name, "real": 0.0, "imag": 0.0, "kind": f"symmetry (|Js| = {r:.1e})"}
            for name, r in zip(self.symmetry, self.symmetry_residual, strict=True)
        ]
        tag = " open" if self.piecewise else ""
        for i, (mu, kind) in enumerate(zip(self.eigenvalues, self.kinds, strict=True)):
            out.append({"mode": f"{i + 1}{tag}", "real": mu.real, "imag": mu.imag, "kind": kind})
        if self.piecewise:
            for i, mu in enumerate(self.eigenvalues_closing):
                out.append({"mode": f"{i + 1} close", "real": mu.real, "imag": mu.imag,
                            "kind": "closing side"})  # fmt: skip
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
    switches, closing, flown = (), None, math.nan
    if kinks:
        verdict = "non-smooth"
        notes.append("the field is not differentiable at the equilibrium: " + ", ".join(kinks))
    elif switches := tuple(lookahead_switches(c, eq.x)):
        # a corner: the look-ahead of dispersion is on (closing) on one side of r.w = 0 and off
        # (opening) on the other; each side is linear, the whole is not (docs/stability.md §4.3)
        j_open, j_close = one_sided_jacobians(c, eq.x, eq.omega, list(switches), rel_step)
        mu, closing = _reduced(j_open, s), _reduced(j_close, s)
        zero = tol * max(1.0, float(np.max(np.abs(mu))))
        kinds = tuple(
            "neutral" if abs(m) <= zero else "centre" if abs(m.real) <= zero
            else "growing" if m.real > 0 else "decaying"
            for m in mu
        )  # fmt: skip
        sides = max(float(mu.real.max()), float(closing.real.max()))
        duration = float(np.clip(8.0 / max(abs(sides), 1e-9), 30.0, 300.0))
        flown = simulated_decay(c, eq, amplitude=1e-8, duration=duration)[0]
        lead = flown
        verdict = (
            "unstable" if flown > FLOWN_TOL else "marginal" if flown >= -FLOWN_TOL else "stable"
        )
        pairs = ", ".join(f"{i}-{j}" for i, j in switches[:6]) + (
            " ..." if len(switches) > 6 else ""
        )
        notes.append(
            f"piecewise linear at the equilibrium: the dispersion look-ahead switches on r.w = 0 "
            f"for pairs {pairs}; eigenvalues of the opening side (t_c = 0) and the closing side; "
            f"verdict and slowest decay rate from a 1e-8 perturbation flown {duration:.0f} s "
            f"(rate {flown:+.4g} 1/s)"
        )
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
        eq, mu, kinds, names, sres, verdict, -lead, kinks, sat, _margins(c, eq.x), jac,
        tuple(notes), switches, closing, flown,
    )  # fmt: skip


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
