"""The simulator loop: sense -> rules -> blend -> act, state in and new state out.

:func:`step` is pure: ``new = step(state, params)``. :func:`simulate` repeats it, records states at the
chosen interval and samples the metrics; it never prints, it reports progress through a callback.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from . import metrics as _metrics
from ._jit import jit
from .kinematics import advance, advance_reference, unit_velocity, wrap_angle
from .mechanisms import decide, decide_reference
from .neighbors import (
    SAME,
    Neighbors,
    knn,
    knn_reference,
    mates_and_threats,
    mates_and_threats_reference,
)
from .params import FlightParams
from .rules import RULES, Rule, RuleOutput, Sense, blend, blend_reference
from .safety import filter_commands, filter_commands_reference
from .state import SwarmState, velocity
from .waypoints import route, route_reference

__all__ = [
    "Run",
    "draw_partners",
    "scripted_rates",
    "scripted_rates_reference",
    "simulate",
    "step",
]

BACKENDS = ("compiled", "reference")
_NO_THREATS = Neighbors(
    np.full((0, 1), -1, np.int64), np.full((0, 1), np.inf), np.zeros(0, np.int64)
)


def track_heading(waypoint: np.ndarray, params: FlightParams) -> np.ndarray:
    """Heading [rad] of each UAV's current route leg ``[N]`` (its last leg once the route is done;
    the current heading is not used, so UAVs without a route get 0 and a meaningless track cost)."""
    first, last = params.waypoint_first, params.waypoint_last
    w = np.clip(waypoint, first, last)
    has = first >= 0
    w = np.where(has, w, 0)
    b = params.waypoints[w]
    a = np.where((w > first)[:, None], params.waypoints[np.maximum(w - 1, 0)], params.route_origin)
    return np.where(has, np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0]), 0.0)


@functools.lru_cache(maxsize=16)
def _no_threats(n: int) -> Neighbors:
    """An empty threat picture for ``n`` UAVs (shared and read-only: nothing writes to it)."""
    out = Neighbors(np.full((n, 1), -1, np.int64), np.full((n, 1), np.inf), np.zeros(n, np.int64))
    for a in (out.idx, out.dist, out.count):
        a.flags.writeable = False
    return out


@jit
def _scripted_kernel(t, scripted, rate, window, out):
    for i in range(out.shape[0]):
        if not scripted[i]:
            out[i] = np.nan
        elif window[i, 0] <= t < window[i, 1]:
            out[i] = rate[i]
        else:
            out[i] = 0.0


def scripted_rates(t: float, scripted, rate, window) -> np.ndarray:
    """Turn-rate override [rad/s] ``[N]`` of the scripted intruders at time ``t`` [s]: their rate
    inside their window ``[N, 2]``, 0 outside it, NaN for every UAV that is not scripted (the rules
    fly it). :func:`scripted_rates_reference` is its NumPy twin."""
    out = np.empty(scripted.shape[0])
    _scripted_kernel(float(t), scripted, rate, window, out)
    return out


def scripted_rates_reference(t: float, scripted, rate, window) -> np.ndarray:
    """NumPy oracle of :func:`scripted_rates`."""
    on = (t >= window[:, 0]) & (t < window[:, 1])
    return np.where(scripted, np.where(on, rate, 0.0), np.nan)


def draw_partners(swarm: np.ndarray, seed: int, draw: int) -> np.ndarray:
    """For each UAV, a member of its own swarm drawn uniformly among the others (-1 if alone).

    Deterministic in ``(seed, draw)``; vectorised (no loop over UAVs).
    """
    n = swarm.shape[0]
    if n == 0:
        return np.empty(0, dtype=np.int64)
    rng = np.random.default_rng([int(seed), 0x5EED, int(draw)])
    order = np.argsort(swarm, kind="stable")
    counts = np.bincount(swarm)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n) - starts[swarm[order]]
    cnt = counts[swarm]
    pick = np.floor(rng.random(n) * np.maximum(cnt - 1, 1)).astype(np.int64)
    pick += pick >= rank  # skip oneself
    partner = order[np.minimum(starts[swarm] + pick, n - 1)]
    return np.where(cnt > 1, partner, -1).astype(np.int64)


def step(
    state: SwarmState,
    params: FlightParams,
    rules: Sequence[Rule] = RULES,
    backend: str = "compiled",
    controller=None,
    clock: list | None = None,
) -> SwarmState:
    """Advance every UAV by one ``params.dt``.

    Args:
        state: the swarm now.
        params: per-UAV parameters; ``params.weights`` has one column per rule in ``rules``.
        rules: the rule table to compose (default: the seed's five).
        backend: ``"compiled"`` (Numba kernels) or ``"reference"`` (NumPy + cKDTree oracles).
        controller: None (the rules fly) or a stateful controller (``controllers.mpc``) whose
            ``command(state, params, target, mates, threats)`` turn rates replace the rule command
            wherever they are not NaN (scripted intruders keep their script). With a controller
            the step is no longer pure: the controller keeps its plans.
        clock: if a list, the wall time [s] of this step's decision is appended to it: the
            mechanisms, the rules, the blend and the safety filter, from the sensed picture and
            the route target to the commanded rates. It is the rules' counterpart of an MPC
            controller's cycle time (``controller.command``), which starts from the same inputs.
    """
    if backend not in BACKENDS:
        raise ValueError(f"expected backend in {BACKENDS}, got {backend!r}")
    if params.weights.shape != (state.n, len(rules)):  # the table and the weights must agree
        raise ValueError(
            f"expected weights shaped [{state.n}, {len(rules)}], got {params.weights.shape}"
        )
    ref = backend == "reference"
    n = state.n
    if params.n_swarms > 1:
        mates, threats = (mates_and_threats_reference if ref else mates_and_threats)(
            state.pos, state.swarm, params.detection, params.max_neighbors
        )
    else:  # one swarm and no intruder: nothing to evade
        find = knn_reference if ref else knn
        mates = find(state.pos, state.swarm, params.detection, params.max_neighbors, SAME)
        threats = _no_threats(n)
    waypoint, target = (route_reference if ref else route)(
        state.pos, state.swarm, state.waypoint, params.waypoints, params.waypoint_first,
        params.waypoint_last, params.route_origin, params.lookahead, params.capture_radius,
        params.n_swarms,
    )  # fmt: skip
    override = None
    if params.any_scripted:  # intruders fly their script, not a decision
        override = (scripted_rates_reference if ref else scripted_rates)(
            state.t, params.scripted, params.scripted_rate, params.scripted_window
        )
    # the swarm's decision: from the sensed picture and the route target to commanded rates
    decision_start = time.perf_counter() if clock is not None else 0.0
    decision = (decide_reference if ref else decide)(state.swarm, threats, params)
    sense = Sense(
        pos=state.pos,
        vel=velocity(state.psi, state.gamma) if ref else unit_velocity(state.psi, state.gamma),
        psi=state.psi,
        gamma=state.gamma,
        swarm=state.swarm,
        mates=mates,
        target=target,
        partner=state.partner,
        min_interval=decision.min_interval,
        collision_radius=params.collision_radius,
        speed=state.speed,
        threats=threats,
        common=decision.common,
        evasion_distance=params.evasion,
        gamma_max=params.gamma_max,
    )
    # every rule writes its row of these [R, N] arrays
    r_n = (len(rules), n)
    psi_k, gamma_k = np.empty(r_n), np.empty(r_n)
    active_k, gain_k = np.empty(r_n, dtype=np.bool_), np.ones(r_n)
    silent = params.silent_rules if len(rules) == len(params.rule_names) else None
    for r, rule in enumerate(rules):
        if silent is not None and silent[r]:
            # weight 0 everywhere: the rule cannot matter
            psi_k[r], gamma_k[r], active_k[r] = state.psi, state.gamma, False
            continue
        if ref:
            o = rule.reference(sense)
            psi_k[r], gamma_k[r], active_k[r] = o.psi, o.gamma, o.active
            if o.gain is not None:
                gain_k[r] = o.gain
        else:
            rule.fn(sense, RuleOutput(psi_k[r], gamma_k[r], active_k[r], gain_k[r]))
    dpsi, dgamma = (blend_reference if ref else blend)(
        psi_k, gamma_k, active_k, gain_k, decision.weights, state.psi, state.gamma
    )
    safety_class = None
    if params.safety_tables is not None:
        # the decision layer filters the rule command on every sensed pair, mates and threats
        filtered, safety_class = (filter_commands_reference if ref else filter_commands)(
            params.safety_tables, state.pos, state.psi, mates.idx, threats.idx, params.safety_on,
            params.k_psi, dpsi, params.psi_rate_max, params.dt,
        )  # fmt: skip
        override = (
            filtered if override is None else np.where(np.isnan(override), filtered, override)
        )
    if clock is not None:
        clock.append(time.perf_counter() - decision_start)
    if controller is not None:
        planned = controller.command(state, params, target, mates, threats)
        override = planned if override is None else np.where(np.isnan(override), planned, override)
    pos, psi, gamma, _, _ = (advance_reference if ref else advance)(
        state.pos, state.psi, state.gamma, state.speed, dpsi, dgamma, params, override
    )
    n_step = state.step + 1
    partner = state.partner
    if params.follow_redraw_steps > 0 and n_step % params.follow_redraw_steps == 0:
        partner = draw_partners(state.swarm, params.seed, n_step // params.follow_redraw_steps)
    return SwarmState(
        t=state.t + params.dt,
        step=n_step,
        pos=pos,
        psi=psi,
        gamma=gamma,
        speed=state.speed,
        swarm=state.swarm,
        waypoint=waypoint,
        partner=partner,
        mode=decision.mode,
        safety=safety_class,
    )


@dataclass(eq=False)
class Run:
    """What one simulation produced.

    Attributes:
        frames_t: ``[F]`` recorded times [s]; frames_pos ``[F, N, 3]``; frames_psi, frames_gamma ``[F, N]``.
        swarm: ``[N]`` swarm ids; n_swarms: number of swarms.
        t: ``[T]`` metric sample times [s].
        min_within: ``[T, S]``; min_across ``[T]``; collisions ``[T]``; scale ``[T, S]`` (see metrics).
        alert: ``[T, S]`` bool, the swarm flew an evasion mode at that sample.
        expanded: ``[T, S]`` bool, the swarm's minimum interval was expanded (member mechanism).
        safety_counts: ``[T', 3]`` UAVs classed free / conflict / emergency by the decision layer at
            each metric sample (empty when no swarm filters).
        heading_change: ``[N]`` integrated |psi'| dt per UAV [rad]; path_change: same for gamma.
        peak_turn_rate: ``[N]`` largest |psi'| [rad/s].
        track_cost: ``[N]`` integrated |wrap(psi - psi_track)| dt [rad s], psi_track the heading of
            the UAV's current route leg (0 for UAVs without a route).
        path_length: ``[N]`` distance flown [m].
        final: the last state.
        controller: the controller's statistics (``MPCController.summary``), None for the rules.
        step_time: ``[K]`` wall time of each step [s] when :func:`simulate` was asked to time them;
            decision_time ``[K]`` the part of each step that decides the commands (see
            :func:`step`'s ``clock``).
    """

    swarm: np.ndarray
    n_swarms: int
    frames_t: list = field(default_factory=list)
    frames_pos: list = field(default_factory=list)
    frames_psi: list = field(default_factory=list)
    frames_gamma: list = field(default_factory=list)
    t: list = field(default_factory=list)
    min_within: list = field(default_factory=list)
    min_across: list = field(default_factory=list)
    collisions: list = field(default_factory=list)
    scale: list = field(default_factory=list)
    alert: list = field(default_factory=list)
    safety_counts: list = field(default_factory=list)
    expanded: list = field(default_factory=list)
    heading_change: np.ndarray | None = None
    peak_turn_rate: np.ndarray | None = None
    track_cost: np.ndarray | None = None
    path_change: np.ndarray | None = None
    path_length: np.ndarray | None = None
    final: SwarmState | None = None
    controller: dict | None = None
    step_time: np.ndarray | None = None
    decision_time: np.ndarray | None = None

    def finish(self) -> Run:
        """Turn the recorded lists into arrays (called once by :func:`simulate`)."""
        self.frames_t = np.asarray(self.frames_t, dtype=float)
        self.frames_pos = np.asarray(self.frames_pos, dtype=float).reshape(-1, self.swarm.size, 3)
        self.frames_psi = np.asarray(self.frames_psi, dtype=float).reshape(-1, self.swarm.size)
        self.frames_gamma = np.asarray(self.frames_gamma, dtype=float).reshape(-1, self.swarm.size)
        self.t = np.asarray(self.t, dtype=float)
        self.min_within = np.asarray(self.min_within, dtype=float).reshape(-1, self.n_swarms)
        self.min_across = np.asarray(self.min_across, dtype=float)
        self.collisions = np.asarray(self.collisions, dtype=np.int64)
        self.scale = np.asarray(self.scale, dtype=float).reshape(-1, self.n_swarms)
        self.alert = np.asarray(self.alert, dtype=bool).reshape(-1, self.n_swarms)
        self.expanded = np.asarray(self.expanded, dtype=bool).reshape(-1, self.n_swarms)
        self.safety_counts = np.asarray(self.safety_counts, dtype=np.int64).reshape(-1, 3)
        return self

    @property
    def duration(self) -> float:
        return float(self.final.t) if self.final is not None else 0.0

    def summary(self) -> dict:
        """Run-level numbers (JSON-ready): worst separations, collisions, scale, manoeuvre cost."""
        extra = {} if self.controller is None else {"controller": self.controller}
        mw = self.min_within.min(axis=0) if self.min_within.size else np.full(self.n_swarms, np.inf)
        return {
            "duration_s": round(float(self.final.t), 9) if self.final is not None else 0.0,
            "n_uav": int(self.swarm.size),
            "n_swarms": int(self.n_swarms),
            "min_separation_within_m": [_finite(v) for v in mw],
            "min_separation_across_m": _finite(self.min_across.min())
            if self.min_across.size
            else None,
            "collision_pair_samples": int(self.collisions.sum()),
            "max_collision_pairs": int(self.collisions.max()) if self.collisions.size else 0,
            "final_scale_m": [float(v) for v in self.scale[-1]] if self.scale.size else [],
            "max_scale_m": [float(v) for v in self.scale.max(axis=0)] if self.scale.size else [],
            "mean_heading_change_rad": float(np.mean(self.heading_change)),
            "mean_turn_rate_rad_s": float(np.mean(self.heading_change)) / max(self.duration, 1e-12),
            "peak_turn_rate_rad_s": float(np.max(self.peak_turn_rate, initial=0.0)),
            "mean_track_cost_rad_s": float(np.mean(self.track_cost)),
            "mean_path_angle_change_rad": float(np.mean(self.path_change)),
            "mean_path_length_m": float(np.mean(self.path_length)),
            **extra,
        }


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def simulate(
    state: SwarmState,
    params: FlightParams,
    n_steps: int,
    record_every: int = 1,
    metrics_every: int = 1,
    rules: Sequence[Rule] = RULES,
    backend: str = "compiled",
    progress: Callable[[int, int], None] | None = None,
    controller=None,
    time_steps: bool = False,
) -> Run:
    """Run ``n_steps`` steps from ``state``.

    Args:
        record_every: record the state every this many steps (and always the first and last).
        metrics_every: sample the metrics every this many steps (and always the first and last).
        progress: called as ``progress(steps_done, n_steps)`` about 100 times over the run.
        controller: passed to every :func:`step` (None: the rules fly); its statistics end up in
            ``Run.controller``.
        time_steps: record the wall time of every step in ``Run.step_time``, and of its decision
            in ``Run.decision_time``.
    """
    if n_steps < 0 or record_every < 1 or metrics_every < 1:
        raise ValueError(
            f"expected n_steps >= 0 and intervals >= 1, got {n_steps}, {record_every}, {metrics_every}"
        )
    n_swarms = int(state.swarm.max()) + 1 if state.n else 0
    run = Run(swarm=state.swarm.copy(), n_swarms=n_swarms)
    heading = np.zeros(state.n)
    pathang = np.zeros(state.n)
    length = np.zeros(state.n)
    tick = max(1, n_steps // 100)

    def observe(s: SwarmState, k: int) -> None:
        if k % record_every == 0 or k == n_steps:
            run.frames_t.append(s.t)
            run.frames_pos.append(s.pos)
            run.frames_psi.append(s.psi)
            run.frames_gamma.append(s.gamma)
        if k % metrics_every == 0 or k == n_steps:
            m = _metrics.sample(s.pos, s.swarm, n_swarms, params.collision_radius)
            run.t.append(s.t)
            run.min_within.append(m.min_within)
            run.min_across.append(m.min_across)
            run.collisions.append(m.collisions)
            run.scale.append(m.scale)
            mode = s.mode if s.mode is not None else np.zeros(s.n, np.int8)
            run.alert.append(np.bincount(s.swarm, weights=mode > 0, minlength=n_swarms) > 0)
            run.expanded.append(np.bincount(s.swarm, weights=mode == 3, minlength=n_swarms) > 0)
            if s.safety is not None:
                run.safety_counts.append(np.bincount(s.safety, minlength=3))

    peak = np.zeros(state.n)
    track = np.zeros(state.n)
    observe(state, 0)
    clock = [] if time_steps else None
    decisions = [] if time_steps else None
    for k in range(1, n_steps + 1):
        if clock is None:
            new = step(state, params, rules, backend, controller)
        else:
            t0 = time.perf_counter()
            new = step(state, params, rules, backend, controller, decisions)
            clock.append(time.perf_counter() - t0)
        dpsi = np.abs(wrap_angle(new.psi - state.psi))
        heading += dpsi
        np.maximum(peak, dpsi / params.dt, out=peak)
        pathang += np.abs(new.gamma - state.gamma)
        length += state.speed * params.dt
        if params.waypoints.shape[0]:
            track += (
                np.abs(wrap_angle(state.psi - track_heading(state.waypoint, params))) * params.dt
            )
        state = new
        observe(state, k)
        if progress is not None and (k % tick == 0 or k == n_steps):
            progress(k, n_steps)
    run.heading_change, run.path_change, run.path_length = heading, pathang, length
    run.peak_turn_rate, run.track_cost = peak, track
    run.final = state
    if controller is not None:
        run.controller = controller.summary()
    if clock is not None:
        run.step_time, run.decision_time = np.asarray(clock), np.asarray(decisions)
    return run.finish()
