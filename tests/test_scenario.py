"""Scenario loading and validation: every bad value names its key, its value and what was expected."""

from __future__ import annotations

import math
import re
import tomllib

import numpy as np
import pytest

from swarmguard import ScenarioError, build, builtin_scenarios, load_scenario
from swarmguard.io import to_toml
from swarmguard.rules import RULE_NAMES
from swarmguard.scenario import parse_scenario, schedule

BASE = """
name = "t"
[simulation]
duration = 10.0
dt = 0.05
[[swarms]]
name = "a"
count = 4
spread = 200.0
waypoints = [[1000.0, 0.0, 100.0]]
"""


def _raw(extra: str = "") -> dict:
    return tomllib.loads(BASE + extra)


def _err(raw: dict) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(raw, "test.toml")
    return info.value


def test_builtins_load_and_build():
    names = builtin_scenarios()
    assert {"single-swarm", "two-swarms"} <= set(names)
    for name in names:
        sc = load_scenario(name)
        state, params = build(sc)
        assert state.n == sc.n_uav == params.n
        assert params.weights.shape == (sc.n_uav, len(RULE_NAMES))


def test_unknown_key_is_named():
    raw = _raw()
    raw["swarms"][0]["uav"] = {"sped": 20.0}
    e = _err(raw)
    assert e.key == "swarms[0].uav.sped"
    assert "no such key" in str(e) and "test.toml" in str(e)


def test_unknown_top_level_key():
    raw = _raw()
    raw["simulaton"] = {}
    assert _err(raw).key == "simulaton"


@pytest.mark.parametrize(
    ("table", "key", "value"),
    [
        ("uav", "speed", 0.0),
        ("uav", "speed", -3.0),
        ("distances", "detection", 0.0),
        ("weights", "cohesion", -0.1),
        ("uav", "load_factor_pitch", 1.0),
    ],
)
def test_bounds(table, key, value):
    raw = _raw()
    raw["swarms"][0][table] = {key: value}
    e = _err(raw)
    assert e.key == f"swarms[0].{table}.{key}"
    assert e.value == value
    assert "expected a number" in str(e)


def test_nan_rejected():
    raw = _raw()
    raw["swarms"][0]["uav"] = {"speed": math.nan}
    e = _err(raw)
    assert e.key == "swarms[0].uav.speed"
    assert "finite" in str(e)


def test_count_below_one():
    raw = _raw()
    raw["swarms"][0]["count"] = 0
    assert _err(raw).key == "swarms[0].count"


def test_wrong_type():
    raw = _raw()
    raw["swarms"][0]["count"] = "four"
    assert _err(raw).key == "swarms[0].count"


def test_no_swarms():
    raw = _raw()
    raw["swarms"] = []
    assert _err(raw).key == "swarms"


def test_distance_order_message():
    raw = _raw()
    raw["swarms"][0]["distances"] = {"extended": 300.0, "evasion": 350.0}
    e = _err(raw)
    assert e.key == "swarms[0].distances.evasion"
    assert "expected evasion < extended (300.0 m), got 350.0" in str(e)


@pytest.mark.parametrize(
    ("lo", "hi"),
    [
        ("extended", "detection"),
        ("min_interval", "evasion"),
        ("collision_radius", "min_interval"),
    ],
)
def test_whole_distance_chain(lo, hi):
    raw = _raw()
    base = load_scenario("single-swarm").swarms[0].distances
    raw["swarms"][0]["distances"] = {lo: getattr(base, hi)}
    assert _err(raw).key == f"swarms[0].distances.{lo}"


def test_expanded_interval_range():
    raw = _raw()
    raw["swarms"][0]["distances"] = {"expanded_interval": 10.0}
    assert _err(raw).key == "swarms[0].distances.expanded_interval"


def test_spread_too_small_for_count():
    raw = _raw()
    raw["swarms"][0]["count"] = 100
    raw["swarms"][0]["spread"] = 50.0
    e = _err(raw)
    assert e.key == "swarms[0].spread"
    assert "collision radius" in str(e)


def test_intervals_relative_to_dt():
    raw = _raw()
    raw["simulation"]["record_interval"] = 0.01
    assert _err(raw).key == "simulation.record_interval"


def test_planar_waypoint_altitude():
    raw = _raw()
    raw["swarms"][0]["waypoints"] = [[1000.0, 0.0, 300.0]]
    assert _err(raw).key == "swarms[0].waypoints[0]"


def test_defaults_table_fills_swarms():
    raw = _raw("\n[defaults.weights]\ncohesion = 2.5\n")
    raw["swarms"].append({"name": "b", "count": 2, "weights": {"cohesion": 0.7}})
    sc = parse_scenario(raw)
    assert sc.swarms[0].weights.cohesion == 2.5
    assert sc.swarms[1].weights.cohesion == 0.7


def test_defaults_unknown_table():
    raw = _raw("\n[defaults.wings]\nspan = 2.0\n")
    assert _err(raw).key == "defaults.wings"


def test_unknown_name_and_bad_toml(tmp_path):
    with pytest.raises(ScenarioError, match="single-swarm"):
        load_scenario("no-such-scenario")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ScenarioError, match="valid TOML"):
        load_scenario(bad)


def test_resolved_scenario_round_trips(tmp_path):
    sc = load_scenario("two-swarms")
    path = tmp_path / "resolved.toml"
    path.write_text(to_toml(sc.model_dump(exclude={"defaults"})))
    again = load_scenario(path)
    assert again.model_dump(exclude={"defaults"}) == sc.model_dump(exclude={"defaults"})


def test_overrides_and_schedule():
    sc = load_scenario("single-swarm", {"simulation.seed": 9, "simulation.duration": 3.0})
    assert sc.simulation.seed == 9
    n_steps, rec, met = schedule(sc)
    assert n_steps == 60 and rec == 10 and met == 1


def test_initial_state_respects_collision_radius_and_seed():
    sc = load_scenario("single-swarm")
    state, _ = build(sc)
    d = np.linalg.norm(state.pos[:, None] - state.pos[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    assert d.min() > sc.swarms[0].distances.collision_radius
    state2, _ = build(load_scenario("single-swarm", {"simulation.seed": 2}))
    assert not np.array_equal(state.pos, state2.pos)
    state3, _ = build(load_scenario("single-swarm"))
    assert np.array_equal(state.pos, state3.pos)


# --- loading: text that is not a scenario, overrides that cannot be applied (issue 10) ---


@pytest.mark.parametrize(
    "data, expected",
    [
        (b'name = "\xff"\n', "UTF-8 text (byte 0xff"),
        (b"\x00\x01\x02binary", "binary data"),
        (b"a = " + b"[" * 100_000 + b"]" * 100_000 + b"\n", "nested less deeply"),
    ],
)
def test_files_that_are_not_utf8_toml_text_raise_scenario_error(tmp_path, data, expected):
    f = tmp_path / "bad.toml"
    f.write_bytes(data)
    with pytest.raises(ScenarioError, match=re.escape(expected)):
        load_scenario(f)


def test_a_utf8_bom_is_accepted(tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b'\xef\xbb\xbfname = "bom"\n[[swarms]]\ncount = 3\n')
    assert load_scenario(f).name == "bom"


def test_numpy_scalars_are_accepted_as_values():
    sc = load_scenario(
        "single-swarm", {"simulation.seed": np.int64(7), "simulation.dt": np.float32(0.1)}
    )
    assert sc.simulation.seed == 7 and isinstance(sc.simulation.seed, int)
    assert (
        parse_scenario(
            {"simulation": {"seed": np.uint8(3)}, "swarms": [{"count": 2}]}
        ).simulation.seed
        == 3
    )


def test_indexed_overrides_reach_arrays_of_tables():
    sc = load_scenario("crossing", {"swarms[*].mechanism": "overall", "swarms[1].count": 5})
    assert [s.mechanism for s in sc.swarms] == ["overall", "overall"]
    assert [s.count for s in sc.swarms] == [8, 5]


@pytest.mark.parametrize(
    "key, expected",
    [
        ("swarms[5].mechanism", "an index below 2"),
        ("simulation.seed.x", "simulation.seed to be a table"),
        ("swarms.count", "swarms to be a table"),
        ("name[0]", "name to be an array of tables"),
        ("", "a dotted key"),
        ("a..b", "a dotted key"),
    ],
)
def test_overrides_that_cannot_be_applied_raise_scenario_error(key, expected):
    with pytest.raises(ScenarioError, match=re.escape(expected)):
        load_scenario("crossing", {key: 1})


def test_a_local_folder_named_like_a_builtin_does_not_hide_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "crossing").mkdir()  # e.g. a results folder
    assert load_scenario("crossing").name == "crossing"


@pytest.mark.parametrize(
    "table, key",
    [
        ("spread = 1e200", "swarms[0].spread"),
        ("center = [1e308, 0.0, 100.0]", "swarms[0].center[0]"),
        ("uav.speed = 1e308", "swarms[0].uav.speed"),
        ("weights.cohesion = 1e300", "swarms[0].weights.cohesion"),
        ("heading_deg = 1e300", "swarms[0].heading_deg"),
    ],
)
def test_values_beyond_the_world_are_refused(tmp_path, table, key):
    # before issue 10's review these gave a cKDTree traceback, or inf scales with exit 0
    f = tmp_path / "big.toml"
    f.write_text(f"[[swarms]]\ncount = 3\n{table}\n")
    with pytest.raises(ScenarioError, match=re.escape(key)):
        load_scenario(f)


def test_intervals_longer_than_the_run_do_not_overflow():
    sc = load_scenario(
        "single-swarm",
        {
            "simulation.duration": 2.0,
            "simulation.record_interval": 1e308,
            "simulation.metrics_interval": 1e308,
            "simulation.follow_redraw": 1e308,
        },
    )
    n_steps, record_every, metrics_every = schedule(sc)
    assert record_every > n_steps and metrics_every > n_steps
    _, params = build(sc)
    assert params.follow_redraw_steps > n_steps


def test_overrides_must_be_a_mapping_and_zero_d_arrays_are_scalars():
    with pytest.raises(ScenarioError, match="a dict of dotted keys"):
        load_scenario("single-swarm", [("simulation.dt", 0.1)])
    assert load_scenario("single-swarm", {"simulation.seed": np.array(3)}).simulation.seed == 3
