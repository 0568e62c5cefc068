"""A control-barrier-function safety filter on the rules' command: a high-order CBF on the
distance for constant-speed, turn-rate-limited UAVs (Xiao & Belta, "High-order control barrier
functions", IEEE TAC 67, 2022; the QP filter of Ames, Xu, Grizzle, Tabuada, IEEE TAC 62, 2017; the
reciprocal split of Wang, Ames, Egerstedt, IEEE T-RO 33, 2017), one small QP per UAV solved by
OSQP.

The barrier. For UAV i and a neighbour j, with p = p_j − p_i, v = v_j − v_i (planar) and r the
protected radius (``separation``), the distance barrier h₀ = |p|² − r² has relative degree 2 in
the turn rates (speed is constant: the turn rate moves the velocity, not the position). The
high-order CBF takes

    ψ₁ = ḣ₀ + α₁ h₀ = 2 p·v + α₁ (|p|² − r²),    α₁ = ``cbf_alpha1``,

and asks ψ̇₁ ≥ −α₂ ψ₁ (α₂ = ``cbf_alpha``). If h₀ ≥ 0 and ψ₁ ≥ 0 at the start and the condition
holds throughout, both stay ≥ 0 (Xiao & Belta, Theorem 4): the pair never closes below r. ψ₁ ≥ 0
reads "closing at most at the rate α₁ (|p|² − r²) / 2|p|": like ORCA's time horizon, 1/α₁ is how
far ahead a closing pair counts. A pair closing at v_c has ψ₁ = 0 near |p| = 2 v_c / α₁ (160 m for
two UAVs at 20 m/s head-on and α₁ = 0.5 1/s): ``cbf_range`` must reach beyond it, since a pair not
yet constrained is not kept in the safe set. With n = (−sin ψ, cos ψ) and turn rates u,

    ψ̇₁ = 2 |v|² + 2 α₁ p·v + 2 p·(V_j u_j n_j − V_i u_i n_i),

linear in the turn rates. Each UAV takes half of the condition for a neighbour that runs the same
filter (every swarm member), g_i u_i ≥ b / 2 with g_i = −2 V_i p·n_i and
b = −α₂ ψ₁ − 2 |v|² − 2 α₁ p·v, and all of it, with u_j = 0 (flying straight, as the MPC predicts
threats), for a scripted intruder. When j is dead ahead or behind, p·n_i = 0 and the turn rate
has no first-order effect on ψ̇₁: an exact head-on is a saddle that only an asymmetry breaks.

The filter. Per UAV i, with u_nom the rules' turn rate sat(k_ψ Δψ, r_max):

    min (u − u_nom)²   s.t.   g_k u ≥ b_k for each neighbour k within ``cbf_range``,  |u| ≤ r_max.

The QP has one variable; OSQP solves it (one solver object, updated per UAV). When u_nom meets
every condition it is the solution and no QP is solved. When the QP is infeasible (the turn-rate
bound cannot meet every condition: a pair already closing too fast for the turn it can make), the
filter says so (``infeasible``) and flies the relaxed QP min (u − u_nom)² + w δ² s.t.
g_k u + δ ≥ b_k, δ ≥ 0, |u| ≤ r_max (w = ``cbf_slack_weight``): the turn rate that violates the
conditions least. Then ψ₁, and later h₀, may go negative.

:func:`filter_reference` solves the same QPs exactly by interval arithmetic (the feasible set of
a one-variable QP is an interval): the tests' oracle.
"""

from __future__ import annotations

import numpy as np

from ..params import FlightParams
from ..state import SwarmState
from .heading import PeerController

__all__ = ["CBFController", "barrier", "constraints", "filter_reference"]


def barrier(p: np.ndarray, v: np.ndarray, r: float, alpha1: float) -> tuple[np.ndarray, np.ndarray]:
    """The pair barriers ``(h0 [K], psi1 [K])``: h₀ = |p|² − r² and ψ₁ = 2 p·v + α₁ h₀ for
    relative positions ``p`` ``[K, 2]`` [m] and velocities ``v`` ``[K, 2]`` [m/s] (neighbour minus
    own), radius ``r`` [m] and α₁ [1/s] (see the module)."""
    h0 = np.einsum("kd,kd->k", p, p) - r * r
    return h0, 2.0 * np.einsum("kd,kd->k", p, v) + alpha1 * h0


def constraints(pos, psi, speed, i, j, cooperative, r: float, alpha1: float, alpha2: float):
    """The CBF conditions of the pairs ``(i, j)`` ``[K]`` as ``g u_i ≥ b``: ``(g [K], b [K],
    psi1 [K], h0 [K])``. ``pos`` ``[N, 2]`` m, ``psi`` ``[N]`` rad, ``speed`` ``[N]`` m/s;
    ``cooperative`` ``[K]`` bool, j runs the same filter (then i takes half of the condition)."""
    vel = speed[:, None] * np.stack([np.cos(psi), np.sin(psi)], axis=1)
    p, v = pos[j] - pos[i], vel[j] - vel[i]
    h0, psi1 = barrier(p, v, r, alpha1)
    drift = 2.0 * np.einsum("kd,kd->k", v, v) + 2.0 * alpha1 * np.einsum("kd,kd->k", p, v)
    n_i = np.stack([-np.sin(psi[i]), np.cos(psi[i])], axis=1)
    g = -2.0 * speed[i] * np.einsum("kd,kd->k", p, n_i)
    b = -alpha2 * psi1 - drift
    b = np.where(cooperative, 0.5 * b, b)
    return g, b, psi1, h0


def _interval(g: np.ndarray, b: np.ndarray, rmax: float) -> tuple[float, float]:
    """The feasible interval of g_k u ≥ b_k, |u| ≤ rmax (lo > hi: empty)."""
    lo, hi = -rmax, rmax
    pos, neg, zero = g > 1e-12, g < -1e-12, np.abs(g) <= 1e-12
    if pos.any():
        lo = max(lo, float(np.max(b[pos] / g[pos])))
    if neg.any():
        hi = min(hi, float(np.min(b[neg] / g[neg])))
    if zero.any() and float(b[zero].max()) > 0.0:
        return 1.0, -1.0
    return lo, hi


def _least_violation(g, b, u_nom, rmax, w) -> float:
    """The relaxed QP's solution: min (u − u_nom)² + w δ², g u + δ ≥ b, δ ≥ 0, |u| ≤ rmax, i.e.
    min over u of (u − u_nom)² + w max_k max(0, b_k − g_k u)², a convex function of one variable
    (reference only: bounded Brent search)."""
    from scipy.optimize import minimize_scalar

    def cost(u):
        return (u - u_nom) ** 2 + w * float(np.maximum(b - g * u, 0.0).max(initial=0.0)) ** 2

    res = minimize_scalar(cost, bounds=(-rmax, rmax), method="bounded", options={"xatol": 1e-10})
    return float(res.x)


def filter_reference(u_nom, rmax, g, b, owner, w=1.0):
    """Exact solutions ``(u [N], feasible [N] bool)`` of the per-UAV QPs: conditions ``g``, ``b``
    ``[K]`` of UAV ``owner`` ``[K]``; nominal ``u_nom`` and bounds ``rmax`` ``[N]`` [rad/s]."""
    n = u_nom.shape[0]
    out, ok = np.clip(u_nom, -rmax, rmax), np.ones(n, bool)
    for k in np.unique(owner):
        sel = owner == k
        lo, hi = _interval(g[sel], b[sel], float(rmax[k]))
        if lo <= hi:
            out[k] = np.clip(u_nom[k], lo, hi)
        else:
            ok[k] = False
            out[k] = _least_violation(g[sel], b[sel], float(u_nom[k]), float(rmax[k]), w)
    return out, ok


class CBFController(PeerController):
    """The collision-cone CBF filter on the rules' command (see module).

    Attributes (beyond :class:`PeerController`'s):
        qp_solves: QPs solved (UAVs whose nominal rate broke a condition).
        infeasible: of them, QPs OSQP found infeasible (the relaxed QP was flown).
        h_min, psi1_min: the smallest h₀ [m²] and ψ₁ [m²/s] seen over the constrained pairs.
    """

    name = "cbf"

    def __init__(self, settings, params: FlightParams, state: SwarmState) -> None:
        super().__init__(settings, params, state)
        import osqp
        import scipy.sparse as sp

        self._osqp, self._sp = osqp, sp
        self.slots = 2 * int(params.max_neighbors)  # conditions per UAV: mates and threats
        self._qp, self._relaxed = self._make(False), self._make(True)
        self.qp_solves = self.infeasible = self.solver_errors = 0
        self.h_min = self.psi1_min = np.inf

    def _make(self, relaxed: bool):
        """One OSQP solver for every UAV's QP, re-used with new data (``update``). The sparsity
        pattern is fixed: ``slots`` condition rows (padded ones free), then the bound |u| ≤ r_max,
        then, relaxed, δ ≥ 0; variables u (and δ)."""
        sp, m = self._sp, self.slots
        if relaxed:
            w = float(self.settings.cbf_slack_weight)
            p = sp.csc_matrix(np.diag([2.0, 2.0 * w]))
            a = np.zeros((m + 2, 2))
            a[:m] = 1.0
            a[m, 0] = a[m + 1, 1] = 1.0
        else:
            p = sp.csc_matrix(np.array([[2.0]]))
            a = np.ones((m + 1, 1))
        qp = self._osqp.OSQP()
        rows = a.shape[0]
        qp.setup(
            p, np.zeros(a.shape[1]), sp.csc_matrix(a), np.full(rows, -np.inf),
            np.full(rows, np.inf), verbose=False, eps_abs=1e-7, eps_rel=1e-7, polishing=False,
            max_iter=4000,
        )  # fmt: skip
        return qp

    def _solve_one(self, u_nom: float, rmax: float, g: np.ndarray, b: np.ndarray):
        """One UAV's QP by OSQP: ``(u, feasible)``; the relaxed QP's ``u`` when it is
        infeasible. Feasibility is decided exactly first (the feasible set of a one-variable QP
        is an interval, :func:`_interval`): OSQP's own infeasibility detection needs thousands of
        ADMM iterations to be sure, and the answer is the same."""
        m, k = self.slots, g.size
        col = np.ones(m + 1)
        col[:k] = g
        lo_u, hi_u = _interval(g, b, rmax)
        if lo_u <= hi_u:
            lo, hi = np.full(m + 1, -np.inf), np.full(m + 1, np.inf)
            lo[:k] = b
            lo[m], hi[m] = -rmax, rmax
            self._qp.update(q=np.array([-2.0 * u_nom]), l=lo, u=hi, Ax=col)
            res = self._qp.solve(raise_error=False)
            if res.info.status_val in (1, 2):  # solved, solved inaccurate
                return float(np.clip(res.x[0], -rmax, rmax)), True
            self.solver_errors += 1  # a feasible QP OSQP did not solve: fly the relaxed one
        # relaxed: g u + δ ≥ b; CSC values column by column (u: m rows + bound; δ: m rows + δ ≥ 0)
        ax = np.concatenate([col[:m], [1.0], np.ones(m), [1.0]])
        lo2, hi2 = np.full(m + 2, -np.inf), np.full(m + 2, np.inf)
        lo2[:k] = b
        lo2[m], hi2[m] = -rmax, rmax
        lo2[m + 1] = 0.0
        self._relaxed.update(q=np.array([-2.0 * u_nom, 0.0]), l=lo2, u=hi2, Ax=ax)
        res = self._relaxed.solve(raise_error=False)
        ok = res.x is not None and np.isfinite(res.x[0])
        if not ok:
            self.solver_errors += 1
        return float(np.clip(res.x[0] if ok else u_nom, -rmax, rmax)), False

    def _decide(self, state, params, nominal_heading, nominal_rate, i, j) -> np.ndarray:
        s = self.settings
        pos = state.pos[:, :2]
        near = np.linalg.norm(pos[j] - pos[i], axis=1) < s.cbf_range
        i, j = i[near], j[near]
        out = nominal_rate.copy()
        if i.size == 0:
            return out
        g, b, psi1, h0 = constraints(
            pos, state.psi, state.speed, i, j, self.members[j], s.separation,
            s.cbf_alpha1, s.cbf_alpha,
        )  # fmt: skip
        self.h_min = min(self.h_min, float(h0.min()))
        self.psi1_min = min(self.psi1_min, float(psi1.min()))
        broken = np.zeros(state.n, bool)
        broken[i[g * nominal_rate[i] < b - 1e-12]] = True
        # each UAV's conditions as one slice of the pairs sorted by UAV
        order = np.argsort(i, kind="stable")
        i, g, b = i[order], g[order], b[order]
        starts = np.searchsorted(i, np.arange(state.n + 1))
        for k in np.flatnonzero(broken):
            sel = slice(starts[k], starts[k + 1])
            self.qp_solves += 1
            u, ok = self._solve_one(
                float(nominal_rate[k]), float(params.psi_rate_max[k]), g[sel], b[sel]
            )
            self.infeasible += int(not ok)
            out[k] = u
        return out

    def extra(self) -> dict:
        return {
            "qp_solves": self.qp_solves,
            "qp_infeasible": self.infeasible,
            "qp_solver_errors": self.solver_errors,
            "h0_min": float(self.h_min) if np.isfinite(self.h_min) else None,
            "psi1_min": float(self.psi1_min) if np.isfinite(self.psi1_min) else None,
        }
