"""Simulation 1: every built-in encounter is a real conflict, and both mechanisms resolve it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmguard import build, simulate
from swarmguard.experiments.encounter import ENCOUNTERS, row, run_all, with_mechanism
from swarmguard.scenario import parse_scenario


@pytest.fixture(scope="module")
def table():
    return {(e.name, e.mechanism): (e, row(e)) for e in run_all()}


@pytest.mark.parametrize("name", ENCOUNTERS)
def test_without_evasion_the_encounter_collides(table, name):
    _, r = table[(name, "none")]
    assert r["collision_pair_samples"] > 0


@pytest.mark.parametrize("mechanism", ["overall", "member"])
@pytest.mark.parametrize("name", ENCOUNTERS)
def test_mechanisms_keep_every_pair_apart_and_reform(table, name, mechanism):
    e, r = table[(name, mechanism)]
    rc = min(s.distances.collision_radius for s in e.scenario.swarms)
    assert r["collision_pair_samples"] == 0
    assert r["min_sep_across_m"] > rc and r["min_sep_within_m"] > rc
    # the swarm evaded (so the mechanism was exercised) and has re-formed by the end
    assert e.run.alert[:, : len(e.scenario.swarms)].any()
    assert math.isfinite(r["time_to_reform_s"])
    # and its route is done: it came back to its planned track and reached the goal
    params = build(e.scenario)[1]
    members = params.waypoint_last >= 0
    assert (e.run.final.waypoint[members] > params.waypoint_last[members]).all()


def test_member_mechanism_expands_the_interval_only_while_a_threat_is_near(table):
    e, _ = table[("crossing", "member")]
    expanded = e.run.expanded[:, 0]
    assert expanded.any() and not expanded[0] and not expanded[-1]
    e_over, _ = table[("crossing", "overall")]
    assert not e_over.run.expanded.any()


def _random_encounter(angle_deg, offset, speed2, mechanism):
    a = math.radians(angle_deg)
    d = 700.0
    swarm = {
        "count": 5, "spread": 200.0, "heading_spread_deg": 5.0, "capture_radius": 150.0,
        "lookahead": 300.0, "mechanism": mechanism,
    }  # fmt: skip
    raw = {
        "name": "random-encounter",
        "simulation": {"duration": 50.0, "dt": 0.05, "seed": 1, "record_interval": 1.0},
        "swarms": [
            {**swarm, "name": "a", "center": [-d, 0.0, 100.0], "heading_deg": 0.0,
             "waypoints": [[3 * d, 0.0, 100.0]]},
            {**swarm, "name": "b", "center": [-d * math.cos(a), offset - d * math.sin(a), 100.0],
             "heading_deg": angle_deg, "uav": {"speed": speed2},
             "waypoints": [[3 * d * math.cos(a), offset + 3 * d * math.sin(a), 100.0]]},
        ],
    }  # fmt: skip
    return with_mechanism(parse_scenario(raw), mechanism)


@settings(
    max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
@given(
    angle=st.floats(30.0, 180.0),
    offset=st.floats(-150.0, 150.0),
    speed2=st.floats(15.0, 30.0),
    mechanism=st.sampled_from(["overall", "member"]),
)
def test_random_encounters_stay_finite_and_within_limits(angle, offset, speed2, mechanism):
    sc = _random_encounter(angle, offset, speed2, mechanism)
    state, params = build(sc)
    run = simulate(state, params, 1000, record_every=20, metrics_every=20)
    for a in (run.frames_pos, run.frames_psi, run.frames_gamma, run.final.pos):
        assert np.isfinite(a).all()
    assert (run.peak_turn_rate <= params.psi_rate_max + 1e-9).all()
    assert (np.abs(run.frames_psi) <= math.pi + 1e-12).all()
    assert (run.frames_gamma == 0.0).all()  # planar
