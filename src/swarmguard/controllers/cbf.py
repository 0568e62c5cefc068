"""A control-barrier-function safety filter on the rules' command, for constant-speed,
turn-rate-limited UAVs: a barrier on the closest point of approach within a look-ahead (the
conflict of air traffic management's state-based detector, ``conflicts.detect``), and one sparse
QP over the whole swarm per step, solved by OSQP (the CBF-QP filter of Ames, Xu, Grizzle,
Tabuada, IEEE TAC 62, 2017; its multi-robot form, Wang, Ames, Egerstedt, IEEE T-RO 33, 2017).

The barrier. For UAV i and a neighbour j, with p = p_j − p_i, v = v_j − v_i (planar), r the
protected radius (``separation``) and T the look-ahead (``lookahead``), the pair's closest point
of approach within the look-ahead is at

    t̄ = clip(−p·v / |v|², 0, T),   m = p + t̄ v   (the miss vector),   h = |m|² − r².

h ≥ 0 reads "no conflict within T": the straight-line paths do not come closer than r in the next
T seconds. The three pieces of t̄ give one formula for the derivative (m·v = 0 where 0 < t̄ < T):

    ḣ = 2 m·v + 2 t̄ m·(a_j − a_i),   a_k = V_k u_k n_k,   n_k = (−sin ψ_k, cos ψ_k),

linear in the turn rates u, of relative degree one wherever the pair is closing (t̄ > 0). The
condition is ḣ ≥ −α h (α = ``cbf_alpha``): g_i u_i + g_j u_j ≥ b with g_i = −2 t̄ V_i m·n_i,
g_j = 2 t̄ V_j m·n_j, b = −α h − 2 m·v. An opening pair (t̄ = 0) has no condition: h = |p|² − r²
grows by itself and no turn moves it at first order.

Why this barrier and not the distance: a constant-speed UAV cannot slow down, so the distance
barrier |p|² − r² has relative degree two, and its high-order CBF (Xiao & Belta, IEEE TAC 67,
2022; this filter's first version) is not feasible under the turn-rate bound: a pair can meet it
and still close too fast for the turn it can make. Here, where 0 < t̄ < T, flying straight keeps
m, so ḣ = 0 and b = −α h ≤ 0 in the safe set: u = 0 meets every such condition at once, whatever
the number of pairs. Only a pair whose conflict sits at the horizon (t̄ = T, still closing there,
m·v < 0) asks for a turn while h ≥ 0, and then for |ḣ| = 2 |m·v| ≤ 2 |m| |v|, which a UAV alone
can give when m lies across its heading and T V r_max ≥ |v| (T ≥ 0.6 s for 20 m/s at
r_max = 2/3 rad/s, head-on at 40 m/s; the default T is 8 s).

Why one QP over the swarm and not one per UAV. The first version split each pair's condition in
halves, one per UAV (Wang et al.'s decentralised form). In the super-conflict every UAV converges
with a neighbour on each side: each half asks it to turn away from that neighbour, left and right
at once, and the halves are infeasible together (traced at N = 8: conditions u ≥ 0.0016 and
u ≤ −0.0015 rad/s) while the pair conditions are not (all turning the same way, the roundabout,
meets them). The joint QP finds that; the halves cannot. So per step:

    min Σ_i (u_i − u_nom,i)² + w Σ_k δ_k
    s.t. g_i u_i + g_j u_j + δ_k ≥ b_k  (pair k with b_k > 0),
         g_i u_i + g_j u_j ≥ b_k        (pair k with b_k ≤ 0),   δ ≥ 0,   |u_i| ≤ r_max,i,

over the members i of every constrained pair (within ``cbf_range``), u_nom the rules' rate
sat(k_ψ Δψ, r_max), scripted intruders flying straight (u_j = 0, as the MPC predicts threats).
The conditions with b_k ≤ 0 stay hard: u = 0 meets them all, so with the slacks the QP is always
feasible and a pair in the safe set is never given up. The urgent ones (b_k > 0: a conflict at the
horizon, or a pair already in conflict, h < 0) carry a slack with the exact (linear) penalty
w = ``cbf_slack_weight``: above the largest multiplier the slacks are 0 whenever the hard QP is
feasible. Each condition is divided by the norm of its gradient (g_i, g_j), so slacks are in
rad/s whatever the pair, and w = 10 per rad/s is above the multipliers met in the benchmark (a
larger w slows OSQP's ADMM without changing the answer: at 1,000 it did not converge in 20,000
iterations on the super-conflict ring of the tests). *Infeasible* (reported as ``infeasible``:
steps, and ``relaxed_conditions``: pair-steps) is a slack above ``_RELAXED`` = 10⁻³ rad/s (0.15 %
of r_max; a smaller slack is within what the solver resolves); those pairs' barriers may go on
falling. When the nominal rates meet every
condition no QP is solved.

Limits: the exact head-on (j dead ahead, m along both headings) has g = 0, a saddle no smooth
barrier resolves by symmetry; any asymmetry breaks it. The QP is centralised, like the
``mpc-central`` baseline: every UAV is assumed to know its constrained neighbours' nominal rates.

:func:`solve_reference` solves the same QP with SciPy's SLSQP: the tests' oracle.
"""

from __future__ import annotations

import numpy as np

from ..params import FlightParams
from ..state import SwarmState
from .heading import PeerController

__all__ = ["CBFController", "barrier", "constraints", "solve_reference", "unordered_pairs"]


def barrier(p: np.ndarray, v: np.ndarray, r: float, horizon: float):
    """The pair barriers ``(h [K], m [K, 2], tbar [K])``: h = |m|² − r² [m²] with the miss vector
    m = p + t̄ v [m] at the closest approach within the look-ahead, t̄ = clip(−p·v/|v|², 0, T) [s],
    for relative positions ``p`` ``[K, 2]`` [m] and velocities ``v`` ``[K, 2]`` [m/s] (neighbour
    minus own), radius ``r`` [m] and look-ahead ``horizon`` T [s] (see the module)."""
    vv = np.einsum("kd,kd->k", v, v)
    pv = np.einsum("kd,kd->k", p, v)
    # no relative motion (vv = 0, e.g. mates in formation): the distance never changes, t̄ = 0
    tbar = np.clip(-pv / np.where(vv > 1e-12, vv, 1.0), 0.0, horizon)
    tbar = np.where(vv > 1e-12, tbar, 0.0)
    m = p + tbar[:, None] * v
    return np.einsum("kd,kd->k", m, m) - r * r, m, tbar


def constraints(pos, psi, speed, i, j, r: float, horizon: float, alpha: float):
    """The CBF conditions of the pairs ``(i, j)`` ``[K]`` as ``g_i u_i + g_j u_j ≥ b``:
    ``(g_i [K], g_j [K], b [K], h [K])``. ``pos`` ``[N, 2]`` m, ``psi`` ``[N]`` rad, ``speed``
    ``[N]`` m/s. An opening pair gets g = 0 and b = min(b, 0) (no condition)."""
    vel = speed[:, None] * np.stack([np.cos(psi), np.sin(psi)], axis=1)
    p, v = pos[j] - pos[i], vel[j] - vel[i]
    h, m, tbar = barrier(p, v, r, horizon)
    n_i = np.stack([-np.sin(psi[i]), np.cos(psi[i])], axis=1)
    n_j = np.stack([-np.sin(psi[j]), np.cos(psi[j])], axis=1)
    g_i = -2.0 * tbar * speed[i] * np.einsum("kd,kd->k", m, n_i)
    g_j = 2.0 * tbar * speed[j] * np.einsum("kd,kd->k", m, n_j)
    b = -alpha * h - 2.0 * np.einsum("kd,kd->k", m, v)
    b = np.where(tbar > 0.0, b, np.minimum(b, 0.0))
    return g_i, g_j, b, h


def unordered_pairs(i: np.ndarray, j: np.ndarray, member: np.ndarray):
    """The sensed pairs ``(i, j)`` ``[K]`` once each: a pair of members once whichever sensed
    the other, a member and an intruder with the member first. ``member`` ``[N]`` bool."""
    keep = member[i]
    i, j = i[keep], j[keep]
    both = member[j]
    a = np.where(both, np.minimum(i, j), i)
    c = np.where(both, np.maximum(i, j), j)
    codes = np.unique(a.astype(np.int64) * (int(member.size) + 1) + c)
    return codes // (member.size + 1), codes % (member.size + 1)


def _matrices(n_var, rows_i, rows_j, g_i, g_j, j_free, soft):
    """The QP's constraint matrix ``A`` (CSC) and bounds over ``[u (n_var), δ (soft)]``: one row
    per condition, then the bounds on u, then δ ≥ 0. ``j_free``: j is a variable (a member)."""
    import scipy.sparse as sp

    k = rows_i.size
    n_soft = int(soft.sum())
    r = np.arange(k)
    slack_col = n_var + np.cumsum(soft) - 1
    rr = np.concatenate(
        [r, r[j_free], r[soft], k + np.arange(n_var), k + n_var + np.arange(n_soft)]
    )
    cc = np.concatenate([rows_i, rows_j[j_free], slack_col[soft], np.arange(n_var),
                         n_var + np.arange(n_soft)])  # fmt: skip
    vv = np.concatenate([g_i, g_j[j_free], np.ones(n_soft), np.ones(n_var), np.ones(n_soft)])
    return sp.csc_matrix((vv, (rr, cc)), shape=(k + n_var + n_soft, n_var + n_soft))


def solve_reference(u_nom, rmax, g_i, g_j, b, rows_i, rows_j, j_free, w):
    """The same QP as :class:`CBFController` (module doc) solved by SciPy's SLSQP, dense: the
    tests' oracle on small problems. Returns ``(u [n], δ [K])`` (δ for every condition, 0 on the
    hard ones)."""
    from scipy.optimize import minimize

    n = u_nom.size
    soft = b > 0.0

    def cost(x):
        return float(np.sum((x[:n] - u_nom) ** 2) + w * np.sum(x[n:]))

    def cons(x):
        u = x[:n]
        uj = np.where(j_free, u[np.where(j_free, rows_j, 0)], 0.0)
        return g_i * u[rows_i] + g_j * uj + np.where(soft, x[n:], 0.0) - b

    x0 = np.concatenate([np.zeros(n), np.maximum(b, 0.0)])
    bounds = [(-r, r) for r in rmax] + [(0.0, None) if s else (0.0, 0.0) for s in soft]
    res = minimize(cost, x0, method="SLSQP", bounds=bounds,
                   constraints=[{"type": "ineq", "fun": cons}],
                   options={"ftol": 1e-12, "maxiter": 500})  # fmt: skip
    return res.x[:n], res.x[n:]


#: a slack above this [rad/s, conditions normalised] is a relaxed (violated) condition: 0.15 %
#: of the default r_max; below it the conditions are met to what the solver resolves
_RELAXED = 1e-3


class CBFController(PeerController):
    """The CPA-barrier filter on the rules' command, one QP per step (see module).

    Attributes (beyond :class:`PeerController`'s):
        qp_solves: QPs solved (steps whose nominal rates broke a condition).
        infeasible: of them, steps with a relaxed condition (the hard QP was infeasible).
        relaxed_conditions: pair-steps whose condition was relaxed.
        unsafe_pair_steps: constrained pair-steps with h < 0 (in conflict within the look-ahead).
        h_min: the smallest h [m²] seen over the constrained pairs.
    """

    name = "cbf"

    def __init__(self, settings, params: FlightParams, state: SwarmState) -> None:
        super().__init__(settings, params, state)
        import osqp

        self._osqp = osqp
        self.qp_solves = self.infeasible = self.solver_errors = 0
        self.relaxed_conditions = self.unsafe_pair_steps = 0
        self.h_min = np.inf

    def _solve(self, u_nom, rmax, g_i, g_j, b, rows_i, rows_j, j_free):
        """The step's QP by OSQP: ``(u [n_var], δ [K])``; None when OSQP fails."""
        import scipy.sparse as sp

        n = u_nom.size
        soft = b > 0.0
        n_soft = int(soft.sum())
        a = _matrices(n, rows_i, rows_j, g_i, g_j, j_free, soft)
        k = b.size
        lo = np.concatenate([b, -rmax, np.zeros(n_soft)])
        hi = np.concatenate([np.full(k, np.inf), rmax, np.full(n_soft, np.inf)])
        # a tiny quadratic on δ keeps the ADMM steps well posed; the linear term is the penalty
        p = sp.diags(np.concatenate([np.full(n, 2.0), np.full(n_soft, 1e-9)])).tocsc()
        q = np.concatenate([-2.0 * u_nom, np.full(n_soft, float(self.settings.cbf_slack_weight))])
        qp = self._osqp.OSQP()
        qp.setup(p, q, a, lo, hi, verbose=False, eps_abs=1e-6, eps_rel=1e-6, polishing=True,
                 max_iter=20000)  # fmt: skip
        res = qp.solve(raise_error=False)
        if res.x is None or not np.all(np.isfinite(res.x)):
            return None
        if res.info.status_val not in (1, 2):  # solved, solved inaccurate: else its last iterate
            self.solver_errors += 1
        delta = np.zeros(k)
        delta[soft] = res.x[n:]
        return np.clip(res.x[:n], -rmax, rmax), delta

    def _decide(self, state, params, nominal_heading, nominal_rate, i, j) -> np.ndarray:
        s = self.settings
        pos = state.pos[:, :2]
        out = nominal_rate.copy()
        i, j = unordered_pairs(i, j, self.members)
        near = np.linalg.norm(pos[j] - pos[i], axis=1) < s.cbf_range
        i, j = i[near], j[near]
        if i.size == 0:
            return out
        g_i, g_j, b, h = constraints(
            pos, state.psi, state.speed, i, j, s.separation, s.lookahead, s.cbf_alpha
        )
        self.h_min = min(self.h_min, float(h.min()))
        self.unsafe_pair_steps += int(np.count_nonzero(h < 0.0))
        # each condition in rad/s: divided by the norm of its gradient in (u_i, u_j), so that
        # one slack threshold and one penalty fit every pair (|g| runs from 0 to ~10⁵ m²/s)
        scale = np.maximum(np.hypot(g_i, g_j), 1e-9)
        g_i, g_j, b = g_i / scale, g_j / scale, b / scale
        j_free = self.members[j]
        u_j = np.where(j_free, nominal_rate[j], 0.0)
        if np.all(g_i * nominal_rate[i] + g_j * u_j >= b - 1e-9):
            return out  # the nominal rates meet every condition: they are the solution
        var = np.unique(np.concatenate([i, j[j_free]]))  # the members in a constrained pair
        rows_i, rows_j = np.searchsorted(var, i), np.searchsorted(var, np.where(j_free, j, i))
        self.qp_solves += 1
        got = self._solve(
            nominal_rate[var], params.psi_rate_max[var], g_i, g_j, b, rows_i, rows_j, j_free
        )
        if got is None:
            self.solver_errors += 1
            return out
        u, delta = got
        relaxed = int(np.count_nonzero(delta > _RELAXED))
        self.relaxed_conditions += relaxed
        self.infeasible += int(relaxed > 0)
        out[var] = u
        return out

    def extra(self) -> dict:
        return {
            # the run summary's line: QPs solved, and those that needed a slack (the fallback)
            "solves": self.qp_solves,
            "solver_failures": self.infeasible,
            "qp_solves": self.qp_solves,
            "qp_infeasible": self.infeasible,
            "relaxed_conditions": self.relaxed_conditions,
            "qp_solver_errors": self.solver_errors,
            "unsafe_pair_steps": self.unsafe_pair_steps,
            "h_min": float(self.h_min) if np.isfinite(self.h_min) else None,
        }
