"""Model-predictive baselines (CasADi + IPOPT) for the seed's simulation 3 (§5.3, Fig. 7).

Two controllers fly the same planar UAVs as the rules (``kinematics.py``): constant speed V, heading
ψ, turn rate r = ψ̇ bounded by ``psi_rate_max``. They plan the turn rates of the next ``horizon``
MPC steps of length ``step`` seconds and fly the first one (held for ``step / dt`` simulator steps,
exactly the zero-order hold the plan assumes), then re-plan.

- :class:`CentralMPC` solves one NLP per swarm: every member's controls, soft separation
  constraints between every pair of members and between every member and its nearest threats.
- :class:`DistributedMPC` solves one NLP per UAV against its nearest mates' predicted paths (their
  previous plans, shifted one step) and its threats' predicted paths (Jacobi iteration: all UAVs
  plan at the same time from the same information).

Prediction model (exact for the simulator's midpoint integration under a held rate r): over one MPC
step of M = step/dt simulator steps,

    ψ⁺ = ψ + r T,   p⁺ = p + V dt · sin(M a)/sin(a) · (cos, sin)(ψ + r T/2),   a = r dt/2, T = M dt

(sin(M a)/sin(a) by its Taylor series to a⁴, error < 1e-9 at the built-in limits). Threats (members
of other swarms, intruders) are predicted flying straight at their current velocity.

Cost per UAV and predicted step k = 1..H (all terms dimensionless, L = V T H the horizon length):

    w_homing ‖p_k − target‖/L + w_cohesion ‖p_k − c_k‖²/L² + w_dispersion Σ_j max(0, 1 − d_jk²/d_min²)²
    + w_effort ((r_k/r_max)² + ((r_k − r_{k−1})/r_max)²)

with target the homing target of the route (``waypoints.route``; the term is off when the route is
done), c_k the centroid of the swarm (central) or of the UAV and its sensed mates (distributed), and
d_jk the distance to mate j. Constraints: |r_k| ≤ r_max is hard (bounds on the decision variables).
The separation constraints are soft: for k = 1..H, every member pair and every (member, threat)
pair within reach should be at least ``separation`` apart, d²/separation² − 1 + s ≥ 0, with one
slack s ≥ 0 per member (the sum of both members' slacks for a member pair) priced in the cost by
the exact penalty w_slack (s + s²). With w_slack large enough, the slack is 0 and the separation
holds whenever some plan meets it; when none does (a threat already too close, or one that turns
against its straight-line prediction) the constraints give way instead of making the NLP
infeasible, so a plan may come closer than ``separation`` (``MPCController.softened`` and
``slack_max`` count how often and how far).

Each NLP is built once (CasADi ``nlpsol`` with parameters) when the controller is made and re-solved
with new parameters, warm-started from the previous plan shifted by one step. A solve that IPOPT
does not report as successful (infeasible, iteration limit, NaN) is a *failure*: the UAV flies its
previous plan's next control (shifted), or, once that plan is used up, the rule command (an override
of NaN, see ``kinematics.advance``). Failures are counted, never raised.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections import Counter
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..neighbors import Neighbors
from ..params import FlightParams
from ..scenario.schema import MPCConfig
from ..state import SwarmState

__all__ = [
    "CONTROLLERS",
    "CentralMPC",
    "DistributedMPC",
    "MPCController",
    "MPCSettings",
    "build_nlp",
    "from_scenario",
    "make_controller",
    "rollout",
]

#: the ``controller`` values a scenario accepts
CONTROLLERS = ("rules", "mpc-central", "mpc-distributed")
_FAR = 1.0e7  # position of an empty slot [m]


#: the MPC options: the scenario's ``[mpc]`` table itself (one record, validated once; SI units).
#: horizon H (MPC steps), step T [s] (a multiple of the simulator's dt; the controller re-plans
#: every T s), separation [m] (the soft minimum distance to mates and threats over the horizon),
#: max_neighbors / max_threats (how many each NLP plans against), the cost weights w_homing,
#: w_cohesion, w_dispersion, w_effort and the slack's exact-penalty weight w_slack, and IPOPT's
#: max_iter (0 forces a failure: for tests) and tol. See ``scenario.schema.MPCConfig``.
MPCSettings = MPCConfig


def _ipopt_options(s: MPCSettings) -> dict:
    return {
        "expand": True,
        "print_time": False,
        "error_on_fail": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": int(s.max_iter),
        "ipopt.tol": float(s.tol),
        "ipopt.acceptable_tol": 10.0 * float(s.tol),
        "ipopt.acceptable_iter": 5,
        # warm start: begin at the shifted previous plan with a small barrier parameter
        "ipopt.warm_start_init_point": "yes",
        "ipopt.mu_init": 1e-3,
    }


def _chord(rate, dt: float, m: int):
    """sin(M a)/sin(a) with a = rate dt / 2, by its Taylor series to a⁴ (CasADi or NumPy)."""
    a2 = (0.5 * rate * dt) ** 2
    return m * (
        1.0 - (m * m - 1.0) * a2 / 6.0 + (m * m - 1.0) * (3.0 * m * m - 7.0) * a2**2 / 360.0
    )


def rollout(
    pos: np.ndarray, psi: np.ndarray, speed: np.ndarray, plan: np.ndarray, dt: float, m: int
) -> np.ndarray:
    """Predicted positions ``[N, H, 2]`` [m] of UAVs at ``pos`` ``[N, 2]``, heading ``psi`` ``[N]``
    [rad], ``speed`` ``[N]`` [m/s], flying ``plan`` ``[N, H]`` [rad/s] (one rate per MPC step of
    ``m`` simulator steps of ``dt`` s): the NumPy twin of the NLP's model."""
    n, h = plan.shape
    out = np.empty((n, h, 2))
    p, a = pos[:, :2].copy(), psi.astype(float).copy()
    t = m * dt
    for k in range(h):
        r = plan[:, k]
        c = speed * dt * _chord(r, dt, m)
        mid = a + 0.5 * r * t
        p = p + c[:, None] * np.stack([np.cos(mid), np.sin(mid)], axis=1)
        a = a + r * t
        out[:, k] = p
    return out


class _Block:
    """A flat CasADi parameter vector assembled from named blocks (packed in the same order)."""

    def __init__(self) -> None:
        self.names: list[tuple[str, int]] = []
        self.syms: list = []

    def add(self, name: str, size: int):
        sym = ca.SX.sym(name, size)
        self.names.append((name, size))
        self.syms.append(sym)
        return sym

    def vector(self):
        return ca.vertcat(*self.syms)

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        parts = []
        for name, size in self.names:
            v = np.asarray(values[name], dtype=float).ravel()
            if v.size != size:
                raise ValueError(f"parameter {name}: expected {size} values, got {v.size}")
            parts.append(v)
        return np.concatenate(parts) if parts else np.zeros(0)


@dataclass
class _NLP:
    """One built NLP: ``n`` members, ``km`` mate slots and ``kt`` threat slots per member."""

    solver: object
    params: _Block
    n: int
    km: int
    kt: int
    n_constraints: int


def build_nlp(n: int, km: int, kt: int, s: MPCSettings, dt: float) -> _NLP:
    """Build the NLP of ``n`` members planned together (``n`` = swarm size for the central MPC,
    1 with ``km`` mate slots for the distributed one). Decision variables: the ``[n, H]`` turn
    rates [rad/s], member-major. Built once; re-solved with new parameters."""
    h, m = int(s.horizon), round(s.step / dt)
    t = m * dt
    u = ca.SX.sym("u", n * h)
    slack = ca.SX.sym("slack", n)  # per member: how far its separation constraints give way
    pb = _Block()
    x0 = pb.add("x0", n * 3)  # x, y [m], psi [rad]
    speed = pb.add("speed", n)
    rmax = pb.add("rmax", n)
    target = pb.add("target", n * 2)
    home = pb.add("home", n)  # 1: homing on, 0: route done
    r_prev = pb.add("r_prev", n)  # rate flown in the last step [rad/s]
    dmin = pb.add("dmin", n)  # minimum interval (dispersion) [m]
    mates = pb.add("mates", n * km * h * 2)
    mate_on = pb.add("mate_on", n * km)
    threats = pb.add("threats", n * kt * h * 2)
    sep2 = float(s.separation) ** 2

    # rollout, single shooting: px[i][k], py[i][k] for k = 1..H
    px, py = [[None] * h for _ in range(n)], [[None] * h for _ in range(n)]
    for i in range(n):
        x, y, a = x0[3 * i], x0[3 * i + 1], x0[3 * i + 2]
        for k in range(h):
            r = u[i * h + k]
            c = speed[i] * dt * _chord(r, dt, m)
            mid = a + 0.5 * r * t
            x, y, a = x + c * ca.cos(mid), y + c * ca.sin(mid), a + r * t
            px[i][k], py[i][k] = x, y

    def slot(block, i, j, k, width):
        base = ((i * width + j) * h + k) * 2
        return block[base], block[base + 1]

    cost = 0
    g = []
    # the members' own centroid per step (the central NLP's cohesion centre)
    own = [(sum(px[j][k] for j in range(n)), sum(py[j][k] for j in range(n))) for k in range(h)]
    for i in range(n):
        length = speed[i] * t * h
        n_mates = ca.sum1(mate_on[i * km : (i + 1) * km]) if km else 0
        for k in range(h):
            dx, dy = px[i][k] - target[2 * i], py[i][k] - target[2 * i + 1]
            cost += s.w_homing * home[i] * ca.sqrt(dx * dx + dy * dy + 1.0) / length
            # cohesion: centroid of the members and the active mate slots
            cx, cy = own[k]
            for j in range(km):
                qx, qy = slot(mates, i, j, k, km)
                cx += mate_on[i * km + j] * qx
                cy += mate_on[i * km + j] * qy
            cnt = n + n_mates
            ex, ey = px[i][k] - cx / cnt, py[i][k] - cy / cnt
            cost += s.w_cohesion * (ex * ex + ey * ey) / (length * length)
            rk = u[i * h + k]
            rp = r_prev[i] if k == 0 else u[i * h + k - 1]
            cost += s.w_effort * ((rk / rmax[i]) ** 2 + ((rk - rp) / rmax[i]) ** 2)
            for j in range(km):
                qx, qy = slot(mates, i, j, k, km)
                d2 = (px[i][k] - qx) ** 2 + (py[i][k] - qy) ** 2
                on = mate_on[i * km + j]
                cost += s.w_dispersion * on * ca.fmax(0, 1 - d2 / dmin[i] ** 2) ** 2
                g.append(d2 / sep2 - 1.0 + slack[i])
            for j in range(kt):
                qx, qy = slot(threats, i, j, k, kt)
                d2 = (px[i][k] - qx) ** 2 + (py[i][k] - qy) ** 2
                g.append(d2 / sep2 - 1.0 + slack[i])
    for i in range(n):
        for j in range(i + 1, n):
            for k in range(h):
                d2 = (px[i][k] - px[j][k]) ** 2 + (py[i][k] - py[j][k]) ** 2
                dm = ca.fmax(dmin[i], dmin[j])
                cost += s.w_dispersion * 2.0 * ca.fmax(0, 1 - d2 / dm**2) ** 2
                g.append(d2 / sep2 - 1.0 + slack[i] + slack[j])
    # exact penalty: the constraints hold whenever they can (slack = 0), and the NLP stays feasible
    # when they cannot (a threat already too close, or one that turns against its prediction)
    cost += s.w_slack * ca.sum1(slack + slack**2)
    nlp = {
        "x": ca.vertcat(u, slack),
        "p": pb.vector(),
        "f": cost,
        "g": ca.vertcat(*g) if g else ca.SX(0, 1),
    }
    solver = ca.nlpsol("mpc", "ipopt", nlp, _ipopt_options(s))
    return _NLP(solver, pb, n, km, kt, len(g))


def _lower_bounds(
    nlp: _NLP, h: int, mate_on: np.ndarray, threat_on: np.ndarray, pair_on: np.ndarray
) -> np.ndarray:
    """``lbg`` of :func:`build_nlp`'s constraints: 0 where a separation constraint is on, -inf
    (IPOPT drops it) for an empty slot or a pair too far apart to meet within the horizon.

    Args: mate_on ``[n, km]``, threat_on ``[n, kt]``, pair_on ``[n (n-1) / 2]`` (i < j, row-major).
    """
    per = np.concatenate([mate_on, threat_on], axis=1).astype(bool)  # [n, km + kt]
    slots = np.repeat(per[:, None, :], h, axis=1).ravel()  # order: i, k, slot
    pairs = np.repeat(np.asarray(pair_on, bool), h)  # order: pair, k
    on = np.concatenate([slots, pairs])
    return np.where(on, 0.0, -np.inf)


class MPCController(ABC):
    """Shared machinery: the re-planning schedule, the plans, the fallback and the statistics.

    Call :meth:`command` once per simulator step (``simulate.step`` does); it re-plans every
    ``settings.step`` seconds and returns the turn-rate override ``[N]`` [rad/s] (NaN: fly the rule
    command; always NaN for scripted intruders, which the controller never flies).

    Attributes:
        cycle_times: wall time [s] of each decision cycle (all NLPs of the swarm(s) and their
            set-up), one entry per re-plan.
        solve_times: wall time [s] of each single NLP solve.
        solves, failures: NLP solves and failed solves so far.
        fallback_plan, fallback_rules: UAV-cycles flown on the shifted previous plan / on the rule
            command after a failure.
        status: IPOPT return statuses counted.
        softened, slack_max: UAV-solves whose separation constraints had to give way (slack >
            1e-3), and the largest slack (1 means a predicted distance of 0).
        build_time: wall time [s] spent building the NLPs.
    """

    name = "mpc"

    def __init__(self, settings: MPCSettings, params: FlightParams, state: SwarmState) -> None:
        if not params.planar:
            raise ValueError("the MPC controllers are planar: set simulation.planar = true")
        m = settings.step / params.dt
        if abs(m - round(m)) > 1e-6 or round(m) < 1:
            raise ValueError(f"mpc.step {settings.step} s is not a multiple of dt {params.dt} s")
        self.settings, self.m, self.h = settings, round(m), int(settings.horizon)
        self.dt = float(params.dt)
        n = state.n
        self.members = ~params.scripted
        self.plan = np.full((n, self.h), np.nan)
        self.current = np.full(n, np.nan)
        self.last_rate = np.zeros(n)
        self.age = np.full(n, self.h, dtype=np.int64)  # MPC steps since each plan was made
        self.cycle_times: list[float] = []
        self.solve_times: list[float] = []
        self.solves = self.failures = self.fallback_plan = self.fallback_rules = 0
        self.status: Counter = Counter()
        self.slack_max, self.softened = 0.0, 0
        t0 = time.perf_counter()
        self._build(params, state)
        self.build_time = time.perf_counter() - t0

    # -- what each variant defines -------------------------------------------------------------
    @abstractmethod
    def _build(self, params: FlightParams, state: SwarmState) -> None:
        """Build the variant's NLPs once (CasADi), for these parameters."""

    @abstractmethod
    def _replan(self, state, params, target, mates, threats, guess, predicted) -> None:
        """Re-solve from the current state, warm-started from ``guess``."""

    # -- shared -------------------------------------------------------------------------------
    def command(
        self,
        state: SwarmState,
        params: FlightParams,
        target: np.ndarray,
        mates: Neighbors,
        threats: Neighbors,
    ) -> np.ndarray:
        """Turn-rate override ``[N]`` [rad/s] for this simulator step (NaN: the rule command).

        Args:
            state: the swarm now; params: its parameters.
            target: ``[N, 3]`` homing targets [m] (NaN: no target), from ``waypoints.route``.
            mates, threats: the sensed neighbours (``neighbors.knn`` SAME / OTHER).
        """
        if state.step % self.m == 0:
            t0 = time.perf_counter()
            # the previous plans shifted one MPC step: warm start, mates' predictions, fallback
            shifted = np.concatenate([self.plan[:, 1:], self.plan[:, -1:]], axis=1)
            self.age += 1
            shifted[self.age >= self.h] = np.nan  # a plan flown to its end is used up
            guess = np.nan_to_num(shifted, nan=0.0)
            predicted = rollout(state.pos, state.psi, state.speed, guess, self.dt, self.m)
            self._straight = rollout(
                state.pos, state.psi, state.speed, np.zeros_like(guess), self.dt, self.m
            )
            self._fallback = shifted
            self._replan(state, params, target, mates, threats, guess, predicted)
            self.current = np.where(self.members, self.plan[:, 0], np.nan)
            self.last_rate = np.nan_to_num(self.current, nan=0.0)
            self.cycle_times.append(time.perf_counter() - t0)
        return self.current

    def _accept(self, rows: np.ndarray, ok: bool, sol: np.ndarray | None, status: str) -> None:
        """Record one solve for the UAVs ``rows``: its plan, or the fallback."""
        self.solves += 1
        self.status[status] += 1
        if ok and sol is not None and np.all(np.isfinite(sol)):
            self.plan[rows] = sol
            self.age[rows] = 0
            return
        self.failures += 1
        old = self._fallback[rows]
        usable = np.isfinite(old[:, 0])
        self.fallback_plan += int(usable.sum())
        self.fallback_rules += int((~usable).sum())
        self.plan[rows] = old  # NaN rows: the rule command

    def _solve(self, nlp: _NLP, values: dict, guess: np.ndarray, rmax: np.ndarray, lbg):
        """Solve ``nlp``; returns ``(ok, controls [n, H] or None, status)``."""
        p = nlp.params.pack(values)
        ub = np.repeat(rmax, self.h)
        x0 = np.concatenate([np.clip(guess.ravel(), -ub, ub), np.zeros(nlp.n)])
        lbx = np.concatenate([-ub, np.zeros(nlp.n)])
        ubx = np.concatenate([ub, np.full(nlp.n, np.inf)])
        t0 = time.perf_counter()
        try:
            res = nlp.solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=np.inf)
            st = nlp.solver.stats()
            ok, status = bool(st.get("success", False)), str(st.get("return_status", "?"))
            x = np.asarray(res["x"]).ravel()
            sol = x[: nlp.n * self.h].reshape(nlp.n, self.h)
            self.slack_max = max(self.slack_max, float(x[nlp.n * self.h :].max(initial=0.0)))
            self.softened += int((x[nlp.n * self.h :] > 1e-3).sum()) if ok else 0
        except RuntimeError as exc:  # CasADi raises on evaluation errors
            ok, status, sol = False, f"error: {exc}".splitlines()[0][:60], None
        self.solve_times.append(time.perf_counter() - t0)
        if sol is not None:
            sol = np.clip(sol, -rmax[:, None], rmax[:, None])  # IPOPT may relax bounds by ~1e-8
        return ok, sol, status

    def _reach(self, speed_i, speed_j) -> np.ndarray:
        """Distance [m] beyond which two UAVs cannot come within ``separation`` in the horizon."""
        return (speed_i + speed_j) * self.m * self.dt * self.h + self.settings.separation

    def _slots(self, rows, state, near: Neighbors, k: int, paths: np.ndarray):
        """The ``k`` nearest neighbours of each row: their predicted ``paths`` ``[len(rows), k,
        H, 2]`` [m], whether the slot is filled ``[len(rows), k]`` and whether its separation
        constraint is on (filled and within reach) ``[len(rows), k]``."""
        idx, dist = near.idx[rows, :k], near.dist[rows, :k]
        if idx.shape[1] < k:
            pad = ((0, 0), (0, k - idx.shape[1]))
            idx = np.pad(idx, pad, constant_values=-1)
            dist = np.pad(dist, pad, constant_values=np.inf)
        on = idx >= 0
        j = np.where(on, idx, 0)
        near_enough = on & (dist < self._reach(state.speed[rows][:, None], state.speed[j]))
        return np.where(on[..., None, None], paths[j], _FAR), on, near_enough

    def _common(self, rows, state, params, target):
        tgt = target[rows, :2]
        home = np.isfinite(tgt).all(axis=1)
        return {
            "x0": np.c_[state.pos[rows, :2], state.psi[rows]],
            "speed": state.speed[rows],
            "rmax": params.psi_rate_max[rows],
            "target": np.where(home[:, None], tgt, 0.0),
            "home": home.astype(float),
            "r_prev": self.last_rate[rows],
            "dmin": params.min_interval[rows],
        }

    def summary(self) -> dict:
        """JSON-ready statistics of the run so far."""
        ct = np.asarray(self.cycle_times) * 1e3
        return {
            "controller": self.name,
            "horizon": self.h,
            "step_s": self.settings.step,
            "build_time_s": self.build_time,
            "cycles": len(self.cycle_times),
            "solves": self.solves,
            "solver_failures": self.failures,
            "fallback_plan_uav_cycles": self.fallback_plan,
            "fallback_rules_uav_cycles": self.fallback_rules,
            "softened_uav_cycles": self.softened,
            "max_slack": self.slack_max,
            "cycle_time_median_ms": float(np.median(ct)) if ct.size else math.nan,
            "cycle_time_max_ms": float(ct.max()) if ct.size else math.nan,
            "status": dict(self.status),
        }


class CentralMPC(MPCController):
    """One NLP per swarm: all its members' turn rates, all member pairs separated (see module)."""

    name = "mpc-central"

    def _build(self, params, state) -> None:
        self.groups = []
        for s in np.unique(state.swarm[self.members]):
            rows = np.flatnonzero((state.swarm == s) & self.members)
            nlp = build_nlp(rows.size, 0, self.settings.max_threats, self.settings, self.dt)
            self.groups.append((rows, nlp, np.triu_indices(rows.size, 1)))

    def _replan(self, state, params, target, mates, threats, guess, predicted) -> None:
        for rows, nlp, (pi, pj) in self.groups:
            values = self._common(rows, state, params, target)
            path, _, t_sep = self._slots(rows, state, threats, nlp.kt, self._straight)
            values.update(mates=np.zeros(0), mate_on=np.zeros(0), threats=path)
            gap = np.linalg.norm(state.pos[rows[pi]] - state.pos[rows[pj]], axis=1)
            pair_on = gap < self._reach(state.speed[rows[pi]], state.speed[rows[pj]])
            lbg = _lower_bounds(nlp, self.h, np.zeros((rows.size, 0)), t_sep, pair_on)
            ok, sol, status = self._solve(nlp, values, guess[rows], values["rmax"], lbg)
            self._accept(rows, ok, sol, status)


class DistributedMPC(MPCController):
    """One NLP per UAV against its nearest mates' predicted paths (see module)."""

    name = "mpc-distributed"

    def _build(self, params, state) -> None:
        s = self.settings
        self.nlp = build_nlp(1, s.max_neighbors, s.max_threats, s, self.dt)

    def _replan(self, state, params, target, mates, threats, guess, predicted) -> None:
        nlp = self.nlp
        for i in np.flatnonzero(self.members):
            rows = np.array([i])
            values = self._common(rows, state, params, target)
            mp, m_on, m_sep = self._slots(rows, state, mates, nlp.km, predicted)
            path, _, t_sep = self._slots(rows, state, threats, nlp.kt, self._straight)
            values.update(mates=mp, mate_on=m_on.astype(float), threats=path)
            lbg = _lower_bounds(nlp, self.h, m_sep, t_sep, np.zeros(0, bool))
            ok, sol, status = self._solve(nlp, values, guess[rows], values["rmax"], lbg)
            self._accept(rows, ok, sol, status)


def make_controller(
    name: str, settings: MPCSettings, params: FlightParams, state: SwarmState
) -> MPCController | None:
    """The controller called ``name`` (``CONTROLLERS``) for this run; None for ``"rules"``."""
    if name == "rules":
        return None
    classes = {"mpc-central": CentralMPC, "mpc-distributed": DistributedMPC}
    if name not in classes:
        raise ValueError(f"expected controller in {CONTROLLERS}, got {name!r}")
    return classes[name](settings, params, state)


def from_scenario(sc, state: SwarmState, params: FlightParams) -> MPCController | None:
    """The controller a validated ``scenario.Scenario`` asks for (None: the rules fly)."""
    return make_controller(sc.controller, sc.mpc, params, state)
