"""Run summaries: manoeuvre measures over members per swarm, truncation diagnostics (issue 10)."""

from __future__ import annotations

import numpy as np
import pytest

import swarmguard as sg
from swarmguard.simulate import simulate, step
from swarmguard.state import TRUNCATED_MATES, TRUNCATED_THREATS


@pytest.fixture(scope="module")
def intruder_run():
    sc = sg.load_scenario("intruder", {"simulation.duration": 60.0})
    state, params = sg.build(sc)
    return sc, params, simulate(state, params, 1200, record_every=100)


def test_summary_is_over_members_not_intruders(intruder_run):
    sc, params, run = intruder_run
    s = run.summary()
    member = ~params.scripted
    assert member.sum() == 8 and s["n_members"] == 8 and s["n_member_swarms"] == 1
    np.testing.assert_array_equal(run.member, member)
    # the intruder's track cost (against heading 0: it has no route) is not in the mean
    assert run.track_cost[~member].mean() > 2 * run.track_cost[member].mean()
    assert s["mean_track_cost_rad_s"] == pytest.approx(run.track_cost[member].mean())
    assert s["mean_heading_change_rad"] == pytest.approx(run.heading_change[member].mean())
    assert s["mean_path_length_m"] == pytest.approx(run.path_length[member].mean())
    assert s["mean_turn_rate_rad_s"] == pytest.approx(
        run.heading_change[member].mean() / run.duration
    )
    assert s["peak_turn_rate_rad_s"] == pytest.approx(run.peak_turn_rate[member].max())
    # lists indexed by swarm (intruders are not swarms)
    assert s["mean_track_cost_rad_s_per_swarm"] == [pytest.approx(s["mean_track_cost_rad_s"])]
    for key in ("heading_change_rad", "turn_rate_rad_s", "path_length_m", "path_angle_change_rad"):
        assert len(s[f"mean_{key}_per_swarm"]) == 1
    # the per-swarm entries are the member swarms' only (no 0.0 scale for the intruder)
    assert len(s["min_separation_within_m"]) == len(s["final_scale_m"]) == len(sc.swarms)
    assert len(s["max_scale_m"]) == s["n_member_swarms"] == len(sc.swarms)


def test_per_swarm_lists_split_the_members():
    sc = sg.load_scenario("crossing", {"simulation.duration": 20.0})
    state, params = sg.build(sc)
    run = simulate(state, params, 400, record_every=100)
    s = run.summary()
    assert s["n_member_swarms"] == 2 and s["n_members"] == state.n
    for k in range(2):
        m = state.swarm == k
        assert s["mean_track_cost_rad_s_per_swarm"][k] == pytest.approx(run.track_cost[m].mean())
        assert s["peak_turn_rate_rad_s_per_swarm"][k] == pytest.approx(run.peak_turn_rate[m].max())
    assert s["mean_track_cost_rad_s"] == pytest.approx(run.track_cost.mean())


@pytest.fixture(scope="module")
def dense():
    # k = 4 in swarms of 8: every member senses 4 of its 7 mates (and of the other swarm's 8)
    sc = sg.load_scenario("crossing", {"simulation.max_neighbors": 4, "simulation.duration": 5.0})
    state, params = sg.build(sc)
    # bring swarm 1 within the detection distance of swarm 0 (200 m east of its centroid)
    b = state.swarm == 1
    pos = state.pos.copy()
    pos[b] += pos[~b].mean(axis=0) - pos[b].mean(axis=0) + np.array([200.0, 0.0, 0.0])
    return state.evolve(pos=pos), params


def test_knn_truncation_is_carried_through_the_step_and_the_summary(dense):
    state, params = dense
    new = step(state, params)
    assert new.knn_truncated.dtype == np.int8 and new.knn_truncated.shape == (state.n,)
    assert (new.knn_truncated & TRUNCATED_MATES).all()
    run = simulate(state, params, 100, metrics_every=10)
    s = run.summary()
    assert run.knn_truncated.shape == run.t.shape == run.threats_truncated.shape
    assert run.knn_truncated[0] == 0  # the initial state has not sensed yet
    assert s["knn_truncated_max"] == state.n and s["metric_samples"] == run.t.size
    assert s["knn_truncated_samples"] == run.t.size - 1
    assert s["threats_truncated_max"] == run.threats_truncated.max() > 0
    # at the default k = 12 nothing is cut in a swarm of 8
    base = sg.build(sg.load_scenario("crossing", {"simulation.duration": 5.0}))
    s0 = simulate(*base, 50).summary()
    assert s0["knn_truncated_max"] == s0["knn_truncated_samples"] == 0


def test_truncation_compiled_and_reference_agree(dense):
    state, params = dense
    a = b = state
    for _ in range(40):
        a, b = step(a, params), step(b, params, backend="reference")
        np.testing.assert_array_equal(a.knn_truncated, b.knn_truncated)
    assert (a.knn_truncated & TRUNCATED_THREATS).any()


def test_one_swarm_has_no_threat_truncation():
    state, params = sg.build(
        sg.load_scenario(
            "single-swarm", {"simulation.max_neighbors": 3, "simulation.duration": 1.0}
        )
    )
    new = step(state, params)
    assert ((new.knn_truncated & TRUNCATED_THREATS) == 0).all()
    assert (new.knn_truncated & TRUNCATED_MATES).any()
