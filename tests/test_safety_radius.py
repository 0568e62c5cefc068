"""The separation the HJI filter protects (``simulation.safety_radius``, issue 12): its tables are
solved for that radius, so a pair held on them keeps it; bad values are one clear error."""

from __future__ import annotations

import math

import pytest

from swarmguard import ScenarioError, build, simulate
from swarmguard.cli import main
from swarmguard.scenario import parse_scenario, schedule, table_spec


def _head_on(radius: float | None, **sim):
    # two single-UAV swarms homing straight through each other (no evasion mechanism): only the
    # filter keeps them apart
    swarm = {"count": 1, "spread": 0.0, "safety": "filter"}
    a = {**swarm, "name": "a", "center": [-300.0, 0.0, 100.0], "heading_deg": 0.0,
         "waypoints": [[3000.0, 0.0, 100.0]]}  # fmt: skip
    b = {**swarm, "name": "b", "center": [300.0, 0.0, 100.0], "heading_deg": 180.0,
         "waypoints": [[-3000.0, 0.0, 100.0]]}  # fmt: skip
    s = {"duration": 40.0, "dt": 0.05, "seed": 1, "safety_grid": 41, **sim}
    if radius is not None:
        s["safety_radius"] = radius
    return parse_scenario({"name": "pair", "simulation": s, "swarms": [a, b]})


def test_a_10_m_protected_radius_keeps_the_pair_10_m_apart(tmp_path_factory, monkeypatch):
    # the same cache folder as test_safety's pair runs: the 5 m tables are shared
    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path_factory.getbasetemp() / "safety-cache"))
    closest = {}
    for radius in (None, 10.0):
        sc = _head_on(radius)
        state, params = build(sc)
        run = simulate(state, params, *schedule(sc))
        assert run.collisions.sum() == 0
        closest[radius] = float(run.min_across.min())
    # the default guards the 5 m collision radius (inflated by the grid): the pair passes inside
    # the 10 m NMAC volume; solved for 10 m, the tables hold it outside
    assert 5.0 < closest[None] < 10.0
    assert closest[10.0] >= 10.0


def test_the_protected_radius_sizes_and_keys_the_tables():
    default, ten = table_spec(_head_on(None)), table_spec(_head_on(10.0))
    assert default.radius == 5.0 and ten.radius == 10.0
    assert default != ten  # a different spec: solved and cached under its own radius
    assert table_spec(_head_on(5.0)) == default  # the default is the collision radius


@pytest.mark.parametrize(
    ("value", "expected"),
    [(0.0, "> 0"), (-1.0, "> 0"), ("ten", "number"), (math.inf, "finite"), (2e7, "<="),
     (3.0, "collision radius"), (60.0, "min_interval")],
)  # fmt: skip
def test_bad_protected_radii_are_one_clear_error(value, expected):
    with pytest.raises(ScenarioError) as info:
        _head_on(value)
    assert info.value.key == "simulation.safety_radius" and expected in str(info.value)


def test_the_cli_refuses_a_protected_radius_below_the_collision_radius(tmp_path, capsys):
    toml = tmp_path / "pair.toml"
    toml.write_text(
        "[simulation]\nduration = 5.0\nsafety_radius = 2.0\n\n"
        '[[swarms]]\nname = "a"\ncount = 2\nsafety = "filter"\n'
        "waypoints = [[1000.0, 0.0, 100.0]]\n"
    )
    out = tmp_path / "run"
    assert main(["run", str(toml), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "simulation.safety_radius" in err and "2.0" in err
    assert not out.exists()


def test_the_benchmark_flies_the_filter_on_the_nmac_volume():
    from swarmguard.conflicts import ConflictSettings
    from swarmguard.experiments import baselines as bl

    raw = bl.super_conflict(3)
    nmac = ConflictSettings().nmac
    for method, (_, _, safety) in bl.METHODS.items():
        sc = bl.scenario_for(raw, method, nmac)
        assert sc.simulation.safety_radius == (nmac if safety == "filter" else None)
    assert bl.scenario_for(raw, "rules+hji/member").simulation.safety_radius is None


def test_the_benchmark_refuses_a_protected_radius_below_the_collision_radius(tmp_path, capsys):
    out = tmp_path / "bl"
    argv = ["experiment", "baselines", "--out", str(out), "--safety-radius", "4", "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--safety-radius" in err and "collision radius" in err
    assert not out.exists()


def test_a_speed_class_of_one_airframe_pair_keeps_its_exact_table():
    # the class table's bands buy nothing when a single pair of the run falls in the class, and
    # make two UAVs of one speed side by side look as if they were closing (issue 12's trace)
    from swarmguard.safety.tables import classed
    from swarmguard.scenario.world import table_specs

    def specs(speeds):
        swarms = [{"name": f"s{i}", "count": 2, "center": [i * 3000.0, 0.0, 100.0],
                   "safety": "filter", "uav": {"speed": v}} for i, v in enumerate(speeds)]  # fmt: skip
        sim = {"duration": 1.0, "safety_speed_classes": 0.1}
        return table_specs(parse_scenario({"name": "t", "swarms": swarms, "simulation": sim}))[0]

    one = specs([20.0, 20.0])
    assert {(s.va, s.vb, s.va_band) for s in one.values()} == {(20.0, 20.0, 0.0)}
    two = specs([20.0, 20.3])  # one class, four airframe pairs: one shared class table
    assert len(set(two.values())) == 1
    (shared,) = set(two.values())
    assert shared.va_band > 0 and shared == classed(next(iter(one.values())), 0.1)


def test_every_uav_of_the_super_conflict_senses_every_other():
    from swarmguard.experiments import baselines as bl

    for n in (2, 5, 100):
        assert bl.scenario_for(bl.super_conflict(n), "orca").simulation.max_neighbors == n - 1
    assert bl.super_conflict(1000)["simulation"]["max_neighbors"] == bl.SUPER_MAX_NEIGHBORS
