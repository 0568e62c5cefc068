"""Simulation 1: every built-in encounter is a real conflict, and both mechanisms resolve it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmguard import build, simulate
from swarmguard.experiments.encounter import (
    ENCOUNTERS,
    REFORM_FACTOR,
    peak_scale_ratio,
    reform_time,
    row,
    run_all,
    with_mechanism,
)
from swarmguard.run import Run
from swarmguard.scenario import parse_scenario

#: encounters whose swarms are not back within REFORM_FACTOR by the end of the 300 s run (none
#: since evasion prefers the route for traffic the same way, docs/results.md simulation 1)
NOT_REFORMED: set[tuple[str, str]] = set()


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
    if (name, mechanism) not in NOT_REFORMED:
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


def test_peak_scale_ratio_is_reported_per_swarm(table):
    for (_, mechanism), (e, r) in table.items():
        n = len(e.scenario.swarms)
        for s in range(2):
            got = r[f"peak_scale_ratio_{s + 1}"]
            if s >= n or mechanism == "none":
                assert math.isnan(got)
                continue
            # independent: the scale over the evading samples, over the scale at the first one
            alert = np.flatnonzero(e.run.alert[:, s])
            scale = e.run.scale[alert[0] : alert[-1] + 1, s]
            assert got == pytest.approx(scale.max() / scale[0])
            assert got >= 1.0


def test_overall_mechanism_keeps_the_scale_within_the_reform_factor(table):
    # before issue 11 swarm 2 opened to 1.32-1.49x under the overall mechanism; with the dispersion
    # of issue 11 (no weave) both swarms stay within the factor throughout the evasion
    for name in ENCOUNTERS:
        _, r = table[(name, "overall")]
        for s in (1, 2):
            got = r[f"peak_scale_ratio_{s}"]
            assert math.isnan(got) or got <= REFORM_FACTOR
        assert r["time_to_reform_s"] == 0.0
    # the member mechanism opens the swarm much wider, and takes time to close it again
    for name in ENCOUNTERS:
        _, r = table[(name, "member")]
        assert r["peak_scale_ratio_1"] > 2.0 and not r["time_to_reform_s"] <= 0


def _hand_run(scale, alert, dt=1.0):
    t = np.arange(len(scale)) * dt
    run = Run(swarm=np.zeros(1, np.int64), n_swarms=1, t=list(t), scale=list(scale))
    run.alert = list(alert)
    run.min_within, run.min_across = [np.inf] * len(t), [np.inf] * len(t)
    run.collisions, run.expanded = [0] * len(t), [False] * len(t)
    return run.finish()


def test_reform_time_and_peak_ratio_on_a_hand_built_series():
    # grows to 1.5x during the evasion and is back within 1.25x before it ends: time to re-form
    # 0, but the peak ratio says it did leave the factor
    run = _hand_run([100, 100, 150, 120, 110, 100], [0, 1, 1, 1, 1, 0])
    assert peak_scale_ratio(run, 0) == pytest.approx(1.5)
    assert reform_time(run, 0) == 0.0
    # still open at the end of the evasion: counted from its last evading sample
    run = _hand_run([100, 100, 200, 180, 130, 125, 90], [0, 1, 1, 1, 0, 0, 0])
    assert peak_scale_ratio(run, 0) == pytest.approx(2.0)
    assert reform_time(run, 0) == pytest.approx(2.0)  # t=3 (last evading) -> t=5 (1.25x)
    # never back: NaN; never evaded: 0 and no ratio
    assert math.isnan(reform_time(_hand_run([100, 100, 200, 200], [0, 1, 1, 0]), 0))
    quiet = _hand_run([100, 300, 100], [0, 0, 0])
    assert reform_time(quiet, 0) == 0.0 and math.isnan(peak_scale_ratio(quiet, 0))


def test_results_md_table_is_what_the_experiment_gives(table):
    # the encounter table in docs/results.md, cell by cell, against a fresh run
    from pathlib import Path

    text = (Path(__file__).parents[1] / "docs" / "results.md").read_text()
    lines = text.splitlines()
    at = next(i for i, ln in enumerate(lines) if ln.startswith("| encounter | mechanism |"))
    keys = [c.strip() for c in lines[at].strip("|").split("|")]
    rows = []
    for ln in lines[at + 2 :]:
        if not ln.startswith("|"):
            break
        rows.append(ln)
    assert len(rows) == len(table)
    for ln in rows:
        cells = dict(zip(keys, (c.strip() for c in ln.strip("|").split("|")), strict=True))
        _, r = table[(cells["encounter"], cells["mechanism"])]
        assert set(keys) == set(r)
        for k in keys[2:]:
            want = r[k]
            if isinstance(want, float) and math.isnan(want):
                assert cells[k] == "-", k
            else:
                assert float(cells[k]) == pytest.approx(want, abs=0.006), (cells["encounter"], k)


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
