"""The simulator loop: sense -> rules -> blend -> act, state in and new state out.

:func:`step` is pure: ``new = step(state, params)``. :func:`simulate` repeats it, records states at the
chosen interval and samples the metrics; it never prints, it reports progress through a callback.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
import time
import weakref
from collections.abc import Callable, Sequence

import numpy as np

from . import budget as _budget
from . import conflicts as _conflicts
from . import metrics as _metrics
from . import threads as _threads
from ._jit import jit, kernel, prange
from .intruders import (
    guided_rates,
    guided_rates_reference,
    scripted_rates,
    scripted_rates_reference,
)
from .kinematics import _advance_kernel, advance, advance_reference, unit_velocity, wrap_angle
from .mechanisms import decide, decide_reference, normal_decision
from .neighbors import (
    _BRUTE_FORCE_MAX_N,
    OTHER,
    SAME,
    Neighbors,
    _brute,
    knn,
    knn_reference,
    mates_and_threats,
    mates_and_threats_reference,
    search_in_cells,
)
from .params import FlightParams
from .rules import RULES, Rule, RuleOutput, Sense, blend, blend_reference
from .rules import evasion as _evasion
from .rules.cells import rules_and_blend_cells
from .rules.following import draw_partners
from .rules.fused import _fused, rules_and_blend
from .run import Run
from .safety.filter import filter_commands, filter_commands_reference
from .state import TRUNCATED_MATES, TRUNCATED_THREATS, SwarmState, _record, velocity
from .waypoints import _holds, _route_kernel, route, route_reference, track_heading

__all__ = ["Run", "check_inputs", "check_inputs_reference", "simulate", "step"]
assert (TRUNCATED_MATES, TRUNCATED_THREATS) == (1, 2)  # step builds the mask from these bits

BACKENDS = ("compiled", "reference")
_NO_THREATS = Neighbors(
    np.full((0, 1), -1, np.int64), np.full((0, 1), np.inf), np.zeros(0, np.int64)
)


@functools.lru_cache(maxsize=16)
def _no_threats(n: int) -> Neighbors:
    """An empty threat picture for ``n`` UAVs (shared and read-only: nothing writes to it)."""
    out = Neighbors(
        np.full((n, 1), -1, np.int64), np.full((n, 1), np.inf), np.zeros(n, np.int64),
        np.zeros(n, np.bool_),
    )  # fmt: skip
    for a in (out.idx, out.dist, out.count, out.truncated):
        a.flags.writeable = False
    return out


#: FlightParams arrays that are not per UAV (every other array has N rows)
_NOT_PER_UAV = frozenset({"waypoints"})


@functools.cache
def _params_arrays() -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(FlightParams) if f.name not in _NOT_PER_UAV)


def _bad(what: str, expected: str, got) -> ValueError:
    return ValueError(f"{what}: expected {expected}, got {got}")


#: params already checked to have N rows in every per-UAV array: params -> N
_PARAMS_ROWS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_STATE_ARRAYS = ("psi", "gamma", "speed", "swarm", "waypoint", "partner")


@kernel(cost=2)  # a dozen comparisons per UAV
def _any_bad(pos, psi, gamma, speed, swarm, waypoint, partner, last, n_swarms, n_wp):
    """Whether any UAV fails :func:`check_inputs_reference`'s value checks (one pass, no
    allocation; the reference then says which and where)."""
    n = pos.shape[0]
    bad = 0
    for i in prange(n):
        if not (
            math.isfinite(pos[i, 0]) and math.isfinite(pos[i, 1]) and math.isfinite(pos[i, 2])
            and math.isfinite(psi[i]) and math.isfinite(gamma[i]) and math.isfinite(speed[i])
            and speed[i] > 0.0 and 0 <= swarm[i] < n_swarms and -1 <= partner[i] < n
            and -1 <= waypoint[i] <= min(last[i] + 1, n_wp)
        ):  # fmt: skip
            bad += 1
    return bad > 0


def check_inputs(state: SwarmState, params: FlightParams) -> None:
    """Check a state and its params at the API boundary; raise a ValueError naming the field.

    The compiled kernels trust their inputs: a swarm id past ``params.n_swarms`` would index out
    of bounds inside one. Checked: ``pos`` ``[N, 3]`` finite; ``psi``, ``gamma``, ``speed``
    ``[N]`` finite with ``speed > 0``; ``swarm`` ids in ``[0, n_swarms)``; ``waypoint`` in
    ``[-1, waypoint_last + 1]`` (``last + 1``: the route is done) and within ``params.waypoints``;
    ``partner`` in ``[-1, N)``; every per-UAV array of ``params`` with N rows.

    The values are checked in one compiled pass (a few µs at N = 10) and the params' rows once
    per params record; on any failure :func:`check_inputs_reference`, the NumPy version, finds
    what failed and raises.
    """
    pos = state.pos
    ok = isinstance(pos, np.ndarray) and pos.ndim == 2 and pos.shape[1] == 3
    ok = ok and pos.dtype == np.float64
    n = pos.shape[0] if ok else -1
    for name in _STATE_ARRAYS if ok else ():
        a = getattr(state, name)
        want = np.float64 if name in ("psi", "gamma", "speed") else np.int64
        if not (isinstance(a, np.ndarray) and a.shape == (n,) and a.dtype == want):
            ok = False
            break
    ok = ok and _PARAMS_ROWS.get(params) == n
    if ok and n and _any_bad(
        pos, state.psi, state.gamma, state.speed, state.swarm, state.waypoint, state.partner,
        params.waypoint_last, int(params.n_swarms), int(params.waypoints.shape[0]),
    ):  # fmt: skip
        ok = False
    if not ok:
        check_inputs_reference(state, params)  # raises, or passes (e.g. int32 ids) and caches


def check_inputs_reference(state: SwarmState, params: FlightParams) -> None:
    """NumPy version of :func:`check_inputs`: the same checks, in order, with the message."""
    pos = state.pos
    if not isinstance(pos, np.ndarray) or pos.ndim != 2 or pos.shape[1] != 3:
        raise _bad("state.pos", "an array shaped [N, 3]", getattr(pos, "shape", type(pos).__name__))
    n = pos.shape[0]
    for name in _STATE_ARRAYS:
        a = getattr(state, name)
        if not isinstance(a, np.ndarray) or a.shape != (n,):
            raise _bad(f"state.{name}", f"an array shaped [{n}]", getattr(a, "shape", a))
    for name in ("swarm", "waypoint", "partner"):
        if getattr(state, name).dtype.kind not in "iu":
            raise _bad(f"state.{name}", "integer ids", getattr(state, name).dtype)
    for name in ("pos", "psi", "gamma", "speed"):
        a = getattr(state, name)
        if not np.isfinite(a).all():
            bad = np.argwhere(~np.isfinite(a))[0]
            raise _bad(
                f"state.{name}", "finite values", f"{a[tuple(bad)]} at {tuple(bad.tolist())}"
            )
    if n == 0:
        return
    if not state.speed.min() > 0:
        i = int(np.argmin(state.speed))
        raise _bad("state.speed", "speeds > 0", f"{state.speed[i]} at UAV {i}")
    lo, hi = int(state.swarm.min()), int(state.swarm.max())
    if lo < 0 or hi >= params.n_swarms:
        i = int(np.argmax((state.swarm < 0) | (state.swarm >= params.n_swarms)))
        raise _bad(
            "state.swarm", f"ids in [0, {params.n_swarms}) (params.n_swarms)",
            f"{state.swarm[i]} at UAV {i}",
        )  # fmt: skip
    for name in _params_arrays():
        a = getattr(params, name)
        if isinstance(a, np.ndarray) and (a.ndim == 0 or a.shape[0] != n):
            raise _bad(f"params.{name}", f"{n} rows (one per UAV)", a.shape)
    _PARAMS_ROWS[params] = n
    w, n_wp = state.waypoint, params.waypoints.shape[0]
    out = (w < -1) | (w > np.minimum(params.waypoint_last + 1, n_wp))
    if out.any():
        i = int(np.argmax(out))
        raise _bad(
            "state.waypoint", f"-1 or an index of params.waypoints ({n_wp}) up to the route's "
            f"last + 1 ({int(params.waypoint_last[i]) + 1})", f"{w[i]} at UAV {i}",
        )  # fmt: skip
    p = state.partner
    if int(p.min()) < -1 or int(p.max()) >= n:
        i = int(np.argmax((p < -1) | (p >= n)))
        raise _bad("state.partner", f"-1 or a UAV index in [0, {n})", f"{p[i]} at UAV {i}")


def step(
    state: SwarmState,
    params: FlightParams,
    rules: Sequence[Rule] = RULES,
    backend: str = "compiled",
    controller=None,
    clock: list | None = None,
    routed: tuple[np.ndarray, np.ndarray] | None = None,
    sensed: tuple[Neighbors, Neighbors] | None = None,
) -> SwarmState:
    """Advance every UAV by one ``params.dt``.

    Args:
        state: the swarm now.
        params: per-UAV parameters; ``params.weights`` has one column per rule in ``rules``.
        rules: the rule table to compose (default: the seed's five).
        backend: ``"compiled"`` (Numba kernels) or ``"reference"`` (NumPy + cKDTree oracles).
        controller: None (the rules fly) or a stateful controller (``controllers.mpc``) whose
            ``command(state, params, target, mates, threats)`` turn rates replace the rule command
            wherever they are not NaN (scripted intruders keep their script). It may return a
            pair ``(psi_rates, gamma_rates)``: then its path-angle rates replace the rule's too.
            With a controller the step is no longer pure: the controller keeps its plans. A
            controller whose ``replaces_rules(state, params)`` returns True promises finite
            rates of both kinds for every UAV: the rules' command, which nothing would read, is
            not computed (unless its output has a NaN after all; not with ``clock``, a scripted
            UAV or a safety filter in the params; see ``SKIP_OVERRIDDEN_RULES``).
        clock: if a list, the wall time [s] of this step's decision is appended to it: the
            mechanisms, the rules, the blend and the safety filter, from the sensed picture and
            the route target to the commanded rates. It is the rules' counterpart of an MPC
            controller's cycle time (``controller.command``), which starts from the same inputs.
        routed: ``(waypoint [N], target [N, 3])`` exactly as ``waypoints.route`` returns them for
            this ``state`` and ``params``, when the caller already computed them (the learning
            environments do, for their observations after the previous step): the step uses them
            instead of computing them again. Trusted, not checked; None: computed here.
        sensed: ``(mates, threats)`` exactly as the step would sense them, when the caller
            already searched them: ``neighbors.mates_and_threats(state.pos, state.swarm,
            params.detection, params.max_neighbors)`` (``params.n_swarms > 1``; with one swarm
            ``knn(..., SAME)`` and an empty threat picture), e.g. for its own measurements
            (``experiments.encounters.fly``). Trusted, not checked; None: searched here.
    """
    if (
        rules is RULES and backend == "compiled" and SMALL_STEP and controller is None
        and clock is None and routed is None and sensed is None
    ):  # fmt: skip
        # a small swarm's whole step, the input check included, in one compiled call (params
        # that took it once, after the full check; None: these inputs need the full check)
        plan = _SMALL_PLANS.get(params)
        if plan is not None:
            new = _small(state, params, plan)
            if new is not None:
                return new
    check_inputs(state, params)  # every call: a caller may have changed the arrays in place
    return _step(state, params, rules, backend, controller, clock, routed, sensed)


def _step(
    state: SwarmState,
    params: FlightParams,
    rules: Sequence[Rule],
    backend: str,
    controller=None,
    clock: list | None = None,
    routed=None,
    sensed=None,
) -> SwarmState:
    """:func:`step` without the input check (``simulate`` checks once, then feeds back step's own
    output). A compiled step above the parallel threshold is timed for the thread tuner
    (``threads.TUNER``), which decides whether its kernels may use their parallel builds."""
    if backend == "compiled":
        if (
            SMALL_STEP and state.pos.shape[0] <= _BRUTE_FORCE_MAX_N and routed is None
            and sensed is None and clock is None and controller is None and params.n_swarms == 1
            and not params.any_scripted and params.safety_tables is None
            and (rules is RULES or tuple(rules) == RULES)
            and params.weights.shape == (state.pos.shape[0], len(RULES))
        ):  # fmt: skip
            new = _small(state, params, _small_plan(params))  # checked: never None here
            if new is not None:  # all serial: nothing for the tuner to time
                return new
        token = _threads.TUNER.begin(state.n * (int(params.max_neighbors) + 4))
        if token is not None:
            t0 = time.perf_counter()
            new = _step_body(state, params, rules, backend, controller, clock, routed, sensed)
            _threads.TUNER.end(token, time.perf_counter() - t0)
            return new
    return _step_body(state, params, rules, backend, controller, clock, routed, sensed)


def _step_body(
    state: SwarmState,
    params: FlightParams,
    rules: Sequence[Rule],
    backend: str,
    controller=None,
    clock: list | None = None,
    routed=None,
    sensed=None,
) -> SwarmState:
    """The step itself (see :func:`_step`)."""
    if backend not in BACKENDS:
        raise ValueError(f"expected backend in {BACKENDS}, got {backend!r}")
    if params.weights.shape != (state.n, len(rules)):  # the table and the weights must agree
        raise ValueError(
            f"expected weights shaped [{state.n}, {len(rules)}], got {params.weights.shape}"
        )
    ref = backend == "reference"
    n = state.n
    default_table = rules is RULES or tuple(rules) == RULES
    # a large swarm's rules run in the search's cell order (rules.cells): ask it for that order.
    # Not with a controller: its command may search again before the rules run, and the order
    # lives in this thread's search workspace
    in_cells = (
        not ref and CELL_RULES and n >= CELL_RULES_MIN_N and default_table and controller is None
    )
    cells = None  # the search in cell order (neighbors.CellOrder), where the step asked for it
    if sensed is not None:  # the caller's (see step)
        mates, threats = sensed
    elif ref:
        if params.n_swarms > 1:
            mates, threats = mates_and_threats_reference(
                state.pos, state.swarm, params.detection, params.max_neighbors
            )
        else:  # one swarm and no intruder: nothing to evade
            mates = knn_reference(
                state.pos, state.swarm, params.detection, params.max_neighbors, SAME
            )
            threats = _no_threats(n)
    elif in_cells:  # the same pictures, and in cell order (valid until this thread's next search)
        two = params.n_swarms > 1
        # the mates' rows in UAV order only for the decision layer's filter (the rules read
        # them in cell order), the threats' for the mechanisms' decision too
        rows = (params.safety_tables is not None,) + ((True,) if two else ())
        pictures, cells = search_in_cells(
            state.pos, state.swarm, params.detection, params.max_neighbors,
            (SAME, OTHER) if two else (SAME,), rows,
        )  # fmt: skip
        mates, threats = pictures if two else (pictures[0], _no_threats(n))
    elif params.n_swarms > 1:
        mates, threats = mates_and_threats(
            state.pos, state.swarm, params.detection, params.max_neighbors
        )
    else:  # one swarm and no intruder: nothing to evade
        mates = knn(state.pos, state.swarm, params.detection, params.max_neighbors, SAME)
        threats = _no_threats(n)
    if routed is not None:  # the caller's (see step)
        waypoint, target = routed
    else:
        waypoint, target = (route_reference if ref else route)(
            state.pos, state.swarm, state.waypoint, params.waypoints, params.waypoint_first,
            params.waypoint_last, params.route_origin, params.lookahead, params.capture_radius,
            params.n_swarms, params.route_hold, params.rejoin,
        )  # fmt: skip
    held = _held(params, waypoint)
    override = override_gamma = None
    if params.any_scripted:  # intruders fly their script, not a decision
        override = (scripted_rates_reference if ref else scripted_rates)(
            state.t, params.scripted, params.scripted_rate, params.scripted_window
        )
        if params.any_guided:  # ... or their waypoints (heading and path angle)
            rp, override_gamma = (guided_rates_reference if ref else guided_rates)(
                state.pos, state.psi, state.gamma, target, params.guided, params
            )
            override = np.where(params.guided, rp, override)
    # the swarm's decision: from the sensed picture and the route target to commanded rates
    decision_start = time.perf_counter() if clock is not None else 0.0
    decision = (decide_reference if ref else decide)(state.swarm, threats, params, held)
    silent = params.silent_rules if len(rules) == len(params.rule_names) else None

    def rule_command():
        """The rules' blended deviations ``(dpsi, dgamma)`` ``[N]``."""
        if cells is not None:
            # a large swarm: the same kernels on the UAVs in cell order, neighbours nearby
            return rules_and_blend_cells(
                cells, threats, state.pos, state.speed, state.psi, state.gamma,
                state.swarm, state.partner, target, decision.min_interval,
                params.collision_radius, params.evasion, params.gamma_max, decision.common,
                silent, decision.weights, _rule_rows(len(rules), n), held,
            )  # fmt: skip
        if (
            not ref and FUSED_RULES and default_table
            and (not _threads.STATE.parallel
                 or n * (int(params.max_neighbors) + 4) < _threads.STATE.min_work)
        ):  # fmt: skip
            # below the parallel threshold: the flight directions, the six rules and the blend in
            # one compiled call, from the same fields a Sense record would hold (none is built)
            return rules_and_blend(
                state.pos, None, state.speed, state.psi, state.gamma, state.swarm, mates,
                state.partner, target, decision.min_interval, params.collision_radius, threats,
                params.evasion, params.gamma_max, decision.common, silent, decision.weights,
                _rule_rows(len(rules), n), held,
            )[1]  # fmt: skip
        else:
            vel = velocity if ref else unit_velocity
            sense = Sense(
                pos=state.pos,
                vel=vel(state.psi, state.gamma),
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
            return _rules_and_blend(sense, rules, silent, ref, decision.weights, held)

    # a controller that flies every UAV in both rates (an environment whose every UAV learns)
    # leaves the rules' command unread: it is not computed (the step is bit for bit the same;
    # checked on the controller's output below, the rules run after all if it left a UAV)
    skip_rules = (
        SKIP_OVERRIDDEN_RULES and controller is not None and clock is None and override is None
        and params.safety_tables is None and not getattr(controller, "uses_rules", False)
        and getattr(controller, "replaces_rules", _never)(state, params)
    )  # fmt: skip
    dpsi, dgamma = (None, None) if skip_rules else rule_command()
    safety_class = off_table = None
    if params.safety_tables is not None:
        # the decision layer filters the rule command on every sensed pair, mates and threats
        # in 3-D, the pairs the UAV can keep vertically apart are held on its path angle
        vertical = None
        if not params.planar:
            protect = (
                params.collision_radius if params.safety_radius is None else params.safety_radius
            )
            vertical = (state.gamma, params.gamma_max, params.gamma_rate_max, state.speed,
                        protect)  # fmt: skip
        out = (filter_commands_reference if ref else filter_commands)(
            params.safety_tables, state.pos, state.psi, mates.idx, threats.idx, params.safety_on,
            params.k_psi, dpsi, params.psi_rate_max, params.dt, params.safety_airframe, vertical,
            state.safety if params.safety_right_of_way else None,
            state.speed if params.planar else state.speed * np.cos(state.gamma),
        )  # fmt: skip
        filtered, safety_class, off_table = out[:3]
        override = (
            filtered if override is None else np.where(np.isnan(override), filtered, override)
        )
        if vertical is not None:
            held = out[3]
            override_gamma = (
                held
                if override_gamma is None
                else np.where(np.isnan(override_gamma), held, override_gamma)
            )
    if clock is not None:
        clock.append(time.perf_counter() - decision_start)
    if controller is not None:
        if getattr(controller, "uses_rules", False):  # a peer method filters the rules' command
            planned = controller.command(state, params, target, mates, threats, nominal=dpsi)
        else:
            planned = controller.command(state, params, target, mates, threats)
        if isinstance(planned, tuple):  # heading and path-angle rates (an env's learners)
            planned, planned_gamma = planned
            override_gamma = (
                planned_gamma
                if override_gamma is None
                else np.where(np.isnan(override_gamma), planned_gamma, override_gamma)
            )
        override = planned if override is None else np.where(np.isnan(override), planned, override)
    if dpsi is None:  # skipped: unread unless the controller left some UAV's rate (NaN)
        if override_gamma is None or np.isnan(override).any() or np.isnan(override_gamma).any():
            dpsi, dgamma = rule_command()
        else:
            dpsi = dgamma = np.zeros(n)  # never read: every rate is overridden
    pos, psi, gamma, _, _ = (advance_reference if ref else advance)(
        state.pos, state.psi, state.gamma, state.speed, dpsi, dgamma, params, override,
        override_gamma,
    )  # fmt: skip
    n_step = state.step + 1
    partner = state.partner
    if params.follow_redraw_steps > 0 and n_step % params.follow_redraw_steps == 0:
        partner = draw_partners(state.swarm, params.seed, n_step // params.follow_redraw_steps)
    # bit masks from the bool pictures without copies: a bool viewed as int8 is 0 or 1
    truncated = mates.truncated.view(np.int8)  # TRUNCATED_MATES == 1
    if params.n_swarms > 1:
        truncated = truncated | (threats.truncated.view(np.int8) << 1)  # TRUNCATED_THREATS == 2
    new = SwarmState(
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
        knn_truncated=truncated,
        off_table=off_table,
    )
    return new


def _never(state, params) -> bool:
    return False


#: a controller whose ``replaces_rules(state, params)`` is true (it flies every UAV in both rates)
#: leaves the rules' command unread, and the step does not compute it; False: always computed
#: (the benchmarks' like-for-like reference, the tests' oracle)
SKIP_OVERRIDDEN_RULES = True


#: a small swarm's whole step (one swarm, the default rules, no intruder, filter or controller)
#: runs as one compiled call (:func:`_small_step`); False: always the general path (its oracle)
SMALL_STEP = True


@jit
def _small_step(
    pos, swarm, detection, k, waypoint, waypoints, first, last, origin, lookahead, rejoin,
    capture_radius, n_swarms, hold, speed, psi, gamma, partner, min_interval, collision_radius,
    evasion_d, gamma_max, common, silent, weights, k_psi, k_gamma, psi_rate_max, gamma_rate_max,
    dt, planar,
):  # fmt: skip
    """The general step's kernels for one swarm of at most ``_BRUTE_FORCE_MAX_N`` UAVs, in its
    order, in one compiled call: :func:`check_inputs`' value checks, the k-NN scan (mates only:
    no other group), the route, the flight directions, the six rules and the blend
    (``rules.fused``), the move. The same functions the general path calls one by one, so the
    same bits (tests/test_fused.py).

    Returns ``(pos, psi, gamma, waypoint, truncated, ok)``: the new state's arrays, ``truncated``
    ``[N]`` int8 (``TRUNCATED_MATES`` or 0). ``ok`` False: some value fails the checks and
    nothing was computed (the first four are the inputs); the caller raises."""
    n = pos.shape[0]
    if _any_bad_serial(
        pos, psi, gamma, speed, swarm, waypoint, partner, last, n_swarms, waypoints.shape[0]
    ):  # before anything indexes by an id
        return pos, psi, gamma, waypoint, np.zeros(0, np.int8), False
    idx, _, _, over = _brute(pos, swarm, detection, 0, k)  # SAME
    wp_out = np.empty_like(waypoint)
    target = np.empty((n, 3))
    _route_kernel(
        pos, swarm, waypoint, waypoints, first, last, origin, lookahead, rejoin, capture_radius,
        n_swarms, hold, wp_out, target,
    )  # fmt: skip
    r_n = (weights.shape[1], n)
    psi_k, gamma_k, active_k, gain_k = (
        np.empty(r_n), np.empty(r_n), np.empty(r_n, np.bool_), np.ones(r_n)
    )  # fmt: skip
    held = np.empty(n, np.bool_)
    for i in range(n):  # as _held
        held[i] = hold[i] and last[i] >= 0 and wp_out[i] == last[i] + 1
    vel, dpsi, dgamma = np.empty((n, 3)), np.empty(n), np.empty(n)
    worst = np.empty((n, 2 * _evasion._N_CAND + 1))
    no_idx, no_dist = np.full((n, 1), -1, np.int64), np.full((n, 1), np.inf)  # no threats
    _fused(
        True, pos, vel, speed, psi, gamma, swarm, idx, partner, target, min_interval,
        collision_radius, no_idx, no_dist, evasion_d, gamma_max, common, silent, weights, held,
        worst, psi_k, gamma_k, active_k, gain_k, dpsi, dgamma,
    )  # fmt: skip
    out_pos, out_psi, out_gamma = np.empty((n, 3)), np.empty(n), np.empty(n)
    out_rp, out_rg = np.empty(n), np.empty(n)
    none = np.full(n, np.nan)  # no override
    _advance_serial(
        pos, psi, gamma, speed, dpsi, dgamma, k_psi, k_gamma, psi_rate_max, gamma_rate_max,
        gamma_max, dt, planar, none, none, out_pos, out_psi, out_gamma, out_rp, out_rg,
    )  # fmt: skip
    truncated = np.empty(n, np.int8)
    for i in range(n):
        truncated[i] = TRUNCATED_MATES if over[i] else 0
    return out_pos, out_psi, out_gamma, wp_out, truncated, True


_advance_serial = _advance_kernel.serial
_any_bad_serial = _any_bad.serial
_F8, _I8 = np.dtype(np.float64), np.dtype(np.int64)
#: per params record that takes the one-call path, what :func:`_small` needs of it (see
#: :func:`_small_plan`); none of its arrays is copied: an array changed in place is seen
_SMALL_PLANS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _small_plan(params: FlightParams) -> tuple:
    """What :func:`_small` needs of ``params``, made once per params record: the shapes and
    dtypes a state must have, the normal decision, and :func:`_small_step`'s arguments that come
    from ``params``.

    Made only from :func:`_step`, after :func:`check_inputs` passed on these params (their rows
    are checked), for one swarm: nothing is detected, so every mechanism gives the normal
    decision (``mechanisms.decide`` with an empty threat picture; tests/test_fused.py)."""
    plan = _SMALL_PLANS.get(params)
    if plan is None:
        n = params.n
        silent = params.silent_rules if len(RULES) == len(params.rule_names) else None
        decision = normal_decision(params)
        want = ((n, 3),) + ((n,),) * 6 + (_F8,) * 4 + (_I8,) * 3
        plan = _SMALL_PLANS[params] = (
            want, decision, float(params.dt),
            (params.waypoints.reshape(-1, 3), params.waypoint_first, params.waypoint_last,
             params.route_origin, params.lookahead, params.rejoin, params.capture_radius,
             int(params.n_swarms), _holds(params.route_hold, n)),
            np.zeros(len(RULES), np.bool_) if silent is None else silent,
            int(params.max_neighbors), bool(params.planar),
        )  # fmt: skip
    return plan


def _small(state: SwarmState, params: FlightParams, plan: tuple) -> SwarmState | None:
    """:func:`step` for a small swarm through :func:`_small_step` (see ``SMALL_STEP``), with
    :func:`check_inputs`' checks: the shapes and dtypes here, the values inside the call.
    None: the state fails them (or is not made of arrays); the caller takes the full check,
    which says what failed."""
    want, decision, dt, route_args, silent, k, planar = plan
    s = state
    try:
        pos, psi, gamma, speed, partner = s.pos, s.psi, s.gamma, s.speed, s.partner
        got = (
            pos.shape, psi.shape, gamma.shape, speed.shape, s.swarm.shape, s.waypoint.shape,
            partner.shape, pos.dtype, psi.dtype, gamma.dtype, speed.dtype, s.swarm.dtype,
            s.waypoint.dtype, partner.dtype,
        )  # fmt: skip
    except AttributeError:
        return None
    if got != want:
        return None
    p = params
    pos, psi, gamma, waypoint, truncated, ok = _small_step(
        pos, s.swarm, p.detection, k, s.waypoint, *route_args, speed, psi, gamma, partner,
        decision.min_interval, p.collision_radius, p.evasion, p.gamma_max, decision.common,
        silent, decision.weights, p.k_psi, p.k_gamma, p.psi_rate_max, p.gamma_rate_max, dt,
        planar,
    )  # fmt: skip
    if not ok:
        return None
    n_step = s.step + 1
    if p.follow_redraw_steps > 0 and n_step % p.follow_redraw_steps == 0:
        partner = draw_partners(s.swarm, p.seed, n_step // p.follow_redraw_steps)
    return _record(
        s.t + dt, n_step, pos, psi, gamma, speed, s.swarm, waypoint, partner, decision.mode,
        None, truncated, None,
    )  # fmt: skip


#: the default rule table runs in the k-NN search's cell order (``rules.cells``) from this many
#: UAVs on, where it was faster than the reorder costs (docs/model.md §3; benchmarks/README.md,
#: "Issue 15: the rules in cell order"); False: never (the test oracle of that path)
CELL_RULES = True
CELL_RULES_MIN_N = 75_000

#: the default rule table below the parallel threshold runs as one compiled call
#: (``rules.fused``); False: always the multi-call path (the fused call's test oracle)
FUSED_RULES = True


_ROWS = threading.local()


def _rule_rows(
    r: int, n: int, fill: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The ``[R, N]`` rows every rule writes (angles, active, gain = 1; ``fill`` False: the
    caller sets the gains), kept from step to step per thread: nothing the step returns refers
    to them, and fresh pages for 6 x 25 bytes per UAV cost more than the rules at a million UAVs
    on a loaded machine (page faults)."""
    rows = getattr(_ROWS, "rows", None)
    if rows is None or rows[0].shape != (r, n):
        rows = _ROWS.rows = (
            np.empty((r, n)),
            np.empty((r, n)),
            np.empty((r, n), np.bool_),
            np.empty((r, n)),
        )
    if fill:
        rows[3].fill(1.0)
    return rows


def _held(params: FlightParams, waypoint: np.ndarray) -> np.ndarray | None:
    """``[N]`` bool, the UAVs loitering on their last waypoint (``waypoint`` the route's new
    one; as ``waypoints.route`` targets them), or None where no swarm holds."""
    if params.route_hold is None:
        return None
    last = params.waypoint_last
    return params.route_hold & (last >= 0) & (waypoint == last + 1)


def _rules_and_blend(
    sense: Sense, rules: Sequence[Rule], silent, ref: bool, weights, held=None
):  # fmt: skip
    """Each rule of ``rules`` in turn, then the blend: the multi-call path (and the reference).
    ``held``: ``[N]`` bool, the UAVs that hold (the blend's hold case), or None."""
    state = sense  # its psi and gamma are the state's
    n = sense.psi.shape[0]
    # every rule writes its row of these [R, N] arrays
    psi_k, gamma_k, active_k, gain_k = _rule_rows(len(rules), n)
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
    names = [rule.name for rule in rules]
    evading = names.index("evasion") if "evasion" in names else -1
    return (blend_reference if ref else blend)(
        psi_k, gamma_k, active_k, gain_k, weights, state.psi, state.gamma, held, evading
    )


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
    conflicts=None,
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
        conflicts: a ``conflicts.ConflictSettings``: accumulate the conflict measures (LoS, NMAC,
            conflicts detected, CPA per pair) at every metric sample into ``Run.conflicts``.
    """
    if n_steps < 0 or record_every < 1 or metrics_every < 1:
        raise ValueError(
            f"expected n_steps >= 0 and intervals >= 1, got {n_steps}, {record_every}, {metrics_every}"
        )
    check_inputs(state, params)  # once: the loop below feeds step's own output back
    n_groups = int(state.swarm.max()) + 1 if state.n else 0
    _budget.check(
        _budget.simulate_cost(state.n, n_groups, n_steps, record_every, metrics_every),
        "simulate",
    )  # before anything is recorded: a run too long to hold is refused, not started
    n_swarms = int(state.swarm.max()) + 1 if state.n else 0
    member = ~np.asarray(params.scripted, dtype=bool)  # scripted intruders are not members
    n_member_swarms = int(state.swarm[member].max()) + 1 if member.any() else 0
    run = Run(
        swarm=state.swarm.copy(), n_swarms=n_swarms, member=member, n_member_swarms=n_member_swarms
    )
    heading = np.zeros(state.n)
    pathang = np.zeros(state.n)
    length = np.zeros(state.n)
    tick = max(1, n_steps // 100)
    log = None if conflicts is None else _conflicts.ConflictLog(conflicts, state.swarm, member)
    # the route: planned length, and the path flown and time when it was completed (NaN: not yet)
    planned = _conflicts.route_lengths(
        params.route_origin, params.waypoints, params.waypoint_first, params.waypoint_last,
        params.capture_radius,
    )  # fmt: skip
    done_path, done_t = np.full(state.n, np.nan), np.full(state.n, np.nan)

    def observe(s: SwarmState, k: int) -> None:
        if k % record_every == 0 or k == n_steps:
            run.frames_t.append(s.t)
            run.frames_pos.append(s.pos)
            run.frames_psi.append(s.psi)
            run.frames_gamma.append(s.gamma)
            if params.safety_tables is not None:  # the decision layer's class (0 before a step)
                run.frames_safety.append(
                    s.safety if s.safety is not None else np.zeros(s.n, np.int8)
                )
        if k % metrics_every == 0 or k == n_steps:
            m = _metrics.sample(s.pos, s.swarm, n_swarms, params.collision_radius)
            run.t.append(s.t)
            run.min_within.append(m.min_within)
            run.min_across.append(m.min_across)
            run.collisions.append(m.collisions)
            run.scale.append(m.scale)
            if log is not None:
                log.update(s.t, s.pos, velocity(s.psi, s.gamma) * s.speed[:, None])
            mode = s.mode if s.mode is not None else np.zeros(s.n, np.int8)
            run.alert.append(np.bincount(s.swarm, weights=mode > 0, minlength=n_swarms) > 0)
            run.expanded.append(np.bincount(s.swarm, weights=mode == 3, minlength=n_swarms) > 0)
            if s.safety is not None:
                run.safety_counts.append(np.bincount(s.safety, minlength=3))
            if s.off_table is not None:
                run.off_table.append(int(s.off_table.sum()))
            tr = s.knn_truncated
            run.knn_truncated.append(
                0 if tr is None else int(np.count_nonzero(tr & TRUNCATED_MATES))
            )
            run.threats_truncated.append(
                0 if tr is None else int(np.count_nonzero(tr & TRUNCATED_THREATS))
            )

    peak = np.zeros(state.n)
    track = np.zeros(state.n)
    observe(state, 0)
    clock = [] if time_steps else None
    decisions = [] if time_steps else None
    for k in range(1, n_steps + 1):
        if clock is None:
            new = _step(state, params, rules, backend, controller)
        else:
            t0 = time.perf_counter()
            new = _step(state, params, rules, backend, controller, decisions)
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
        finished = np.isnan(done_t) & (state.waypoint > params.waypoint_last)
        done_path[finished], done_t[finished] = length[finished], state.t
        observe(state, k)
        if progress is not None and (k % tick == 0 or k == n_steps):
            progress(k, n_steps)
    run.heading_change, run.path_change, run.path_length = heading, pathang, length
    run.peak_turn_rate, run.track_cost = peak, track
    run.route_planned, run.route_done_path, run.route_done_t = planned, done_path, done_t
    run.conflicts = log
    run.final = state
    if controller is not None:
        run.controller = controller.summary()
    if clock is not None:
        run.step_time, run.decision_time = np.asarray(clock), np.asarray(decisions)
    return run.finish()
