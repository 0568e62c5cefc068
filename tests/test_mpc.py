"""The MPC baselines (CasADi + IPOPT): the same encounter, the manoeuvre limits, the fallback."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmguard import build, simulate, step
from swarmguard.controllers import (
    CentralMPC,
    DistributedMPC,
    MPCSettings,
    from_scenario,
    make_controller,
    rollout,
)
from swarmguard.controllers.mpc import build_nlp
from swarmguard.experiments import runtime as rt
from swarmguard.kinematics import advance, wrap_angle
from swarmguard.scenario import ScenarioError, load_scenario, parse_scenario, schedule


def small(controller: str, duration: float = 20.0, **mpc) -> dict:
    """A swarm of 3 meets an intruder head-on (the built-in ``intruder`` encounter, shrunk)."""
    return {
        "name": "small",
        "controller": controller,
        "simulation": {"duration": duration, "dt": 0.05, "seed": 1, "planar": True},
        "mpc": mpc,
        "swarms": [
            {
                "count": 3,
                "center": [0.0, 0.0, 100.0],
                "spread": 140.0,
                "waypoints": [[5000.0, 0.0, 100.0]],
                "lookahead": 400.0,
            }
        ],
        "intruders": [{"start": [700.0, 80.0, 100.0], "heading_deg": 180.0}],
    }


def fly(raw: dict):
    sc = parse_scenario(raw)
    state, params = build(sc)
    ctrl = from_scenario(sc, state, params)
    return sc, params, ctrl, simulate(state, params, *schedule(sc), controller=ctrl)


@pytest.mark.parametrize("controller", ["mpc-central", "mpc-distributed"])
def test_mpc_flies_the_encounter_safely_within_the_limits(controller):
    _, params, _, run = fly(_aimed(small(controller)))
    s = run.summary()
    assert s["collision_pair_samples"] == 0
    assert s["min_separation_across_m"] > 10.0  # the intruder was avoided
    assert s["min_separation_within_m"][0] > 10.0
    members = ~params.scripted
    assert np.all(run.peak_turn_rate[members] <= params.psi_rate_max[members] + 1e-9)
    c = s["controller"]
    assert c["controller"] == controller and c["cycles"] == 40
    assert c["solver_failures"] <= c["solves"] // 10
    # it kept flying east, on its route
    assert run.final.pos[members, 0].min() > 250.0
    # the encounter is a real conflict: without an evasion mechanism the rules ignore the
    # intruder, so the members fly the same paths with or without it; aimed at where a member
    # will be, the intruder passes inside the collision radius of the rules' swarm
    _, _, _, rules = fly(_aimed(small("rules")))
    assert rules.summary()["min_separation_across_m"] < 5.0


def _aimed(raw: dict) -> dict:
    """``raw`` with its intruder aimed, head-on, at where a member of the rules' swarm (flying
    without the intruder) is half-way through the run."""
    alone = {**raw, "controller": "rules", "intruders": []}
    _, _, _, run = fly(alone)
    k = len(run.frames_t) // 2
    target, t = run.frames_pos[k, 0], run.frames_t[k]
    speed = 20.0  # the intruder's default speed, flying west (heading 180 deg)
    start = [float(target[0] + speed * t), float(target[1]), float(target[2])]
    return {**raw, "intruders": [{"start": start, "heading_deg": 180.0}]}


@pytest.mark.parametrize("controller", ["mpc-central", "mpc-distributed"])
def test_the_plan_is_held_between_replans(controller):
    sc = parse_scenario(small(controller, duration=4.0))
    state, params = build(sc)
    ctrl = from_scenario(sc, state, params)
    members = ~params.scripted
    m, windows = ctrl.m, 8
    assert m == 10  # mpc.step 0.5 s / dt 0.05 s
    commanded, flown = [], []
    for _ in range(windows * m):
        new = step(state, params, controller=ctrl)
        commanded.append(ctrl.current[members].copy())
        flown.append(wrap_angle(new.psi - state.psi)[members] / params.dt)
        state = new
    assert len(ctrl.cycle_times) == windows  # one re-plan per MPC step, none in between
    commanded = np.reshape(commanded, (windows, m, -1))
    flown = np.reshape(flown, (windows, m, -1))
    assert np.isfinite(commanded).all()  # every command came from a plan, none from the rules
    # inside each window: the rate planned at its start, held bit for bit, and flown as commanded
    np.testing.assert_array_equal(commanded, np.broadcast_to(commanded[:, :1], commanded.shape))
    np.testing.assert_allclose(flown, commanded, rtol=0, atol=1e-9)
    # the re-plans do change it (a plan re-solved every step would also change inside a window)
    jumps = np.abs(np.diff(commanded[:, 0], axis=0))  # [windows - 1, members]
    assert (jumps > 1e-4).any(axis=1).sum() >= windows // 2


def test_the_rules_run_is_unchanged_without_a_controller():
    raw = small("rules")
    _, _, ctrl, a = fly(raw)
    assert ctrl is None
    state, params = build(parse_scenario(raw))
    b = simulate(state, params, *schedule(parse_scenario(raw)))
    assert np.array_equal(a.frames_pos, b.frames_pos)


def test_rollout_is_the_simulator_under_a_held_rate():
    sc = parse_scenario(small("mpc-central"))
    state, params = build(sc)
    m, h = 10, 3
    plan = np.tile(np.array([[0.5, -0.3, 0.0]]), (state.n, 1))
    predicted = rollout(state.pos, state.psi, state.speed, plan, params.dt, m)
    pos, psi, gamma = state.pos, state.psi, state.gamma
    zero = np.zeros(state.n)
    for k in range(h):
        for _ in range(m):
            pos, psi, gamma, _, _ = advance(
                pos, psi, gamma, state.speed, zero, zero, params, np.full(state.n, plan[0, k])
            )
        np.testing.assert_allclose(predicted[:, k], pos[:, :2], atol=1e-6)


def test_a_forced_solver_failure_falls_back_to_the_rules_and_is_recorded():
    # max_iter = 0: IPOPT stops before its first iteration, every solve fails
    _, params, ctrl, run = fly(small("mpc-distributed", duration=5.0, max_iter=0))
    c = run.summary()["controller"]
    assert c["solves"] == 3 * 10 and c["solver_failures"] == c["solves"]
    assert c["fallback_rules_uav_cycles"] == c["solves"]  # no plan ever: the rule command
    assert c["status"] == {"Maximum_Iterations_Exceeded": c["solves"]}
    assert np.all(np.isnan(ctrl.current[~params.scripted]))
    # and the UAVs flew the rules: exactly the rules run
    _, _, _, rules = fly(small("rules", duration=5.0))
    assert np.array_equal(run.frames_pos, rules.frames_pos)


def test_a_failure_after_good_plans_flies_the_previous_plan_shifted():
    sc = parse_scenario(small("mpc-central", duration=1.0))
    state, params = build(sc)
    ctrl = from_scenario(sc, state, params)
    run = simulate(state, params, 10, controller=ctrl)  # one good plan
    plan = ctrl.plan.copy()
    assert np.isfinite(plan[~params.scripted]).all()
    broken = build_nlp(3, 0, ctrl.settings.max_threats, MPCSettings(max_iter=0), params.dt)
    ctrl.groups = [(rows, broken, pairs) for rows, _, pairs in ctrl.groups]
    simulate(run.final, params, 1, controller=ctrl)
    members = ~params.scripted
    np.testing.assert_array_equal(ctrl.current[members], plan[members, 1])
    assert ctrl.failures == 1 and ctrl.fallback_plan == 3 and ctrl.fallback_rules == 0


def test_controller_options_are_validated():
    with pytest.raises(ScenarioError) as e:
        parse_scenario(small("mpc"))
    assert e.value.key == "controller"
    with pytest.raises(ScenarioError) as e:
        parse_scenario(small("mpc-central", step=0.33))
    assert e.value.key == "mpc.step"
    raw = small("mpc-distributed")
    raw["simulation"]["planar"] = False
    with pytest.raises(ScenarioError) as e:
        parse_scenario(raw)
    assert e.value.key == "controller"
    with pytest.raises(ScenarioError) as e:
        parse_scenario(small("mpc-central", horizon=0))
    assert e.value.key == "mpc.horizon"
    # the default controller leaves the resolved scenario as it was
    dumped = load_scenario("crossing").model_dump()
    assert "controller" not in dumped and "mpc" not in dumped
    assert load_scenario("crossing", {"controller": "mpc-central"}).model_dump()["controller"]


def test_make_controller():
    sc = parse_scenario(small("mpc-central"))
    state, params = build(sc)
    assert make_controller("rules", MPCSettings(), params, state) is None
    assert isinstance(make_controller("mpc-central", MPCSettings(), params, state), CentralMPC)
    assert isinstance(
        make_controller("mpc-distributed", MPCSettings(), params, state), DistributedMPC
    )
    with pytest.raises(ValueError):
        make_controller("pid", MPCSettings(), params, state)


def test_runtime_experiment_measures_every_controller(tmp_path):
    ms = rt.run_all(sizes=(2, 4), rule_sizes=(30,), max_n_mpc=2, duration=2.0)
    got = {(m.controller, m.n) for m in ms}
    assert got == {
        ("overall", 2), ("overall", 4), ("overall", 30), ("member", 2), ("member", 4),
        ("member", 30), ("mpc-central", 2), ("mpc-distributed", 2),
    }  # fmt: skip
    rows, extra = rt.results(ms, {})
    by = {(r["controller"], r["n"]): r for r in rows}
    assert by[("overall", 2)]["cycles"] == 40 and by[("mpc-central", 2)]["cycles"] == 4
    assert all(r["p10_ms"] <= r["median_ms"] <= r["p90_ms"] for r in rows)
    # the rules' decision is part of their whole step; the MPCs have no whole-step time
    for m in ms:
        if m.controller.startswith("mpc"):
            assert m.step_times is None and math.isnan(by[(m.controller, m.n)]["step_median_ms"])
        else:
            assert m.step_times.shape == m.cycle_times.shape
            assert (m.cycle_times < m.step_times).all()
    assert (
        extra["speed_ratio"]["overall_vs_mpc_central_at_10"]
        != extra["speed_ratio"]["overall_vs_mpc_central_at_10"]
    )  # no N = 10 in this run: NaN
    assert rt.save_figure(tmp_path, ms)[0].stat().st_size > 1000
    assert math.isclose(rt.fit_exponent([2, 4, 8], [1.0, 8.0, 64.0]), 3.0)
