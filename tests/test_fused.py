"""The fused small-N rule step (``rules.fused``): the six rules and the blend in one compiled call
give the same bits as the multi-call step, and the reference's values, over whole flights."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

import swarmguard
from swarmguard.rules import RULE_NAMES
from swarmguard.rules.fused import ORDER
from swarmguard.scenario import parse_scenario

STEPS = 300
#: steps flown before the comparison: the swarms meet about 1,450-1,600 steps in
APPROACH = 1_400
#: the module (``swarmguard.simulate`` the attribute is the function)
sim = importlib.import_module("swarmguard.simulate")


def _crossing(mechanism: str, count: int, silent: str | None = None):
    """The built-in crossing (two swarms at 90°) with ``count`` UAVs each, flying ``mechanism``,
    flown until just before they meet; ``silent``: a rule given weight 0 (the step skips it)."""
    raw = swarmguard.load_scenario("crossing").model_dump()
    for s in raw["swarms"]:
        s["mechanism"] = mechanism
        s["count"] = count
        if silent is not None:
            s["weights"][silent] = 0.0
    state, params = swarmguard.build(parse_scenario(raw))
    for _ in range(APPROACH):
        state = swarmguard.step(state, params)
    return state, params


def _fly(state, params, backend="compiled"):
    out = []
    for _ in range(STEPS):
        state = swarmguard.step(state, params, backend=backend)
        out.append(state)
    return out


def test_the_fused_call_computes_the_default_table():
    assert ORDER == RULE_NAMES


def _count_calls(monkeypatch, name: str) -> list:
    """Wrap ``simulate.<name>`` so that each call appends to the returned list."""
    calls, fn = [], getattr(sim, name)

    def counted(*args):
        calls.append(1)
        return fn(*args)

    monkeypatch.setattr(sim, name, counted)
    return calls


@pytest.mark.parametrize(
    ("mechanism", "count", "silent"),
    [("member", 8, None), ("overall", 8, None), ("member", 60, "following"), ("none", 8, None)],
)
def test_fused_step_equals_the_multi_call_step_and_the_reference(
    monkeypatch, mechanism, count, silent
):
    state, params = _crossing(mechanism, count, silent)
    calls = _count_calls(monkeypatch, "rules_and_blend")
    one = _fly(state, params)
    assert len(calls) == STEPS  # every step took the fused path
    monkeypatch.setattr(sim, "FUSED_RULES", False)
    many = _fly(state, params)
    assert len(calls) == STEPS  # ... and none of these
    ref = _fly(state, params, "reference")
    for a, b, r in zip(one, many, ref, strict=True):
        for f in ("pos", "psi", "gamma", "waypoint", "partner", "mode"):
            x, y = getattr(a, f), getattr(b, f)
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), f  # bit for bit
        np.testing.assert_allclose(a.pos, r.pos, rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.angle(np.exp(1j * (a.psi - r.psi))), 0.0, atol=1e-9)
        np.testing.assert_array_equal(a.mode, r.mode)
    end = one[-1]
    turned = np.abs(np.angle(np.exp(1j * (end.psi - state.psi))))
    assert (turned > 1e-3).any()  # the rules steered
    if mechanism != "none":
        assert any((s.mode != 0).any() for s in one)  # the mechanism switched: evasion in force


def test_other_rule_tables_and_large_swarms_take_the_multi_call_path(monkeypatch):
    state, params = _crossing("member", 8)
    monkeypatch.setattr(sim, "rules_and_blend", lambda *a: pytest.fail("fused for a custom table"))
    rules = tuple(reversed(swarmguard.RULES))
    swarmguard.step(state, params, rules=rules)  # another order: not the fused table
    if swarmguard.get_threads() < 2:
        return  # one thread: every step is below the threshold
    monkeypatch.setattr(swarmguard.threads.STATE, "min_work", 1)  # "above the threshold"
    monkeypatch.setattr(swarmguard.threads.STATE, "tune", False)  # parallel builds allowed
    swarmguard.step(state, params)


def _one_swarm(count: int, planar: bool, mechanism: str | None = None, track: bool = False):
    """The built-in single swarm with ``count`` UAVs, two waypoints 400 m apart, flown by the
    default path (the route captures both within :data:`SMALL_STEPS`); ``mechanism``: the
    swarm's evasion mechanism (None: the scenario's); ``track``: on a track with a rejoin radius
    that most members start beyond."""
    raw = swarmguard.load_scenario("single-swarm").model_dump()
    raw["simulation"]["planar"] = planar
    raw["simulation"]["follow_redraw"] = 1.0  # partners redrawn every 20 steps
    s = raw["swarms"][0]
    if mechanism is not None:
        s["mechanism"] = mechanism
    s["count"], s["spread"] = count, 20.0 * count**0.5 + 100.0
    s["waypoints"] = [[300.0, 0.0, 100.0], [300.0, 400.0, 100.0 if planar else 120.0]]
    if track:
        s["lookahead"], s["rejoin_radius"] = 200.0, 60.0
    return swarmguard.build(parse_scenario(raw))


SMALL_STEPS = 1_500


@pytest.mark.parametrize(
    ("count", "planar", "mechanism", "track"),
    [(10, True, None, False), (40, False, None, False), (96, True, None, False),
     (24, False, "member", False), (30, True, None, True)],
)  # fmt: skip
def test_the_one_call_small_step_equals_the_general_step_and_the_reference(
    monkeypatch, count, planar, mechanism, track
):
    start, params = _one_swarm(count, planar, mechanism, track)
    if track:  # most members start beyond the rejoin radius: the pull is in the flight
        off = np.linalg.norm(start.pos - start.pos.mean(axis=0), axis=1)
        assert (off > params.rejoin).mean() > 0.5
    if mechanism is not None:
        # one swarm senses no threat: the one call flies the normal decision, as decide gives
        assert params.any_mechanism
        got = sim.decide(start.swarm, sim._no_threats(start.n), params)
        want = sim.normal_decision(params)
        for f in ("weights", "min_interval", "common", "mode"):
            assert np.array_equal(getattr(got, f), getattr(want, f)), f
    calls = _count_calls(monkeypatch, "_small_step")
    runs = {}
    for key, on in (("small", True), ("general", False)):
        monkeypatch.setattr(sim, "SMALL_STEP", on)
        state, out = start, []
        for _ in range(SMALL_STEPS):
            state = swarmguard.step(state, params)
            out.append(state)
        runs[key] = out
    assert len(calls) == SMALL_STEPS  # the first flight took the one-call path, the second not
    assert runs["small"][-1].waypoint.min() == 2  # both waypoints captured on the way
    for i, (a, b) in enumerate(zip(runs["small"], runs["general"], strict=True)):
        for f in ("pos", "psi", "gamma", "waypoint", "partner", "mode", "knn_truncated"):
            x, y = getattr(a, f), getattr(b, f)
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), (i, f)  # bit for bit
        assert a.t == b.t and a.step == b.step
    ref = start
    # and the reference's values (a shorter flight: the NumPy step). The two round differently
    # (ulps), and the flock amplifies it: 7e-9 m at step 200 measured for 24 UAVs in 3-D, 1e-13
    # at step 100; a wrong rule or route would be metres off
    tol = 1e-7
    for i in range(0, 200):
        ref = swarmguard.step(ref, params, backend="reference")
        a = runs["small"][i]
        np.testing.assert_allclose(a.pos, ref.pos, rtol=0, atol=tol)
        np.testing.assert_allclose(np.angle(np.exp(1j * (a.psi - ref.psi))), 0.0, atol=tol)
        np.testing.assert_array_equal(a.knn_truncated, ref.knn_truncated)
    turned = np.abs(np.angle(np.exp(1j * (runs["small"][-1].psi - start.psi))))
    assert (turned > 1e-3).all()  # every UAV steered


def test_the_small_step_is_only_for_one_swarm_of_few_uavs_and_the_default_path(monkeypatch):
    monkeypatch.setattr(sim, "_small_step", lambda *a: pytest.fail("one-call path taken"))
    state, params = swarmguard.build(swarmguard.load_scenario("crossing"))  # two swarms
    swarmguard.step(state, params)
    state, params = _one_swarm(97, True)  # above the brute-force size
    swarmguard.step(state, params)
    state, params = _one_swarm(10, True)
    swarmguard.step(state, params, rules=tuple(reversed(swarmguard.RULES)))  # another table
    swarmguard.step(state, params, backend="reference")
    swarmguard.step(state, params, clock=[])  # the decision timed: the general path


@pytest.mark.parametrize("count", [10, 200])
def test_the_steps_own_output_passes_the_fast_input_check(monkeypatch, count):
    # the NumPy check is the slow path for inputs the compiled pass cannot vouch for: a state
    # the step made (arrays allocated by the kernels) must never need it
    state, params = _one_swarm(count, True)
    state = swarmguard.step(state, params)  # the params' rows checked once, by the reference
    monkeypatch.setattr(
        sim, "check_inputs_reference", lambda *a: pytest.fail("slow input check taken")
    )
    for _ in range(25):  # partners redrawn at step 20
        state = swarmguard.step(state, params)
