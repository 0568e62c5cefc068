"""The decision layer's tables: sizing, radius inflation, and the cache (issue 10, claims 2 and 3)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarmguard.reach.cache as cache_mod
from swarmguard import build, load_scenario
from swarmguard.reach.cache import CacheWarning
from swarmguard.safety.tables import TableSpec, pair_tables, table_grid, table_radius
from swarmguard.scenario import table_spec


def _cell(grid) -> float:
    return float(np.hypot(*grid.spacing[:2]))


def test_default_table_margin_is_at_least_the_final_cell():
    # the default airframe pair at 41^3: the margin used to be computed on the grid for R + 2 m
    # (4.39 m) while the final grid's cell diagonal is 4.56 m
    sc = load_scenario("crossing", {"swarms[*].safety": "filter"})
    spec = table_spec(sc)
    r = table_radius(spec)
    assert r - spec.radius >= _cell(table_grid(spec, r))
    assert r - spec.radius > 4.5


@settings(max_examples=60, deadline=None)
@given(
    va=st.floats(5, 60),
    vb=st.floats(5, 60),
    ua=st.floats(0.05, 2.0),
    ub=st.floats(0.0, 2.0),
    radius=st.floats(0.5, 20),
    n=st.integers(11, 201),
    margin=st.floats(0, 30),
)
def test_table_radius_covers_margin_and_final_cell(va, vb, ua, ub, radius, n, margin):
    spec = TableSpec(va=va, ua=ua, vb=vb, ub=ub, radius=radius, n=n, margin=margin)
    r = table_radius(spec)
    assert r - radius >= margin
    assert r - radius >= _cell(table_grid(spec, r))
    # and not needlessly large: within a hair of the larger of the two
    assert r - radius <= max(margin, _cell(table_grid(spec, r))) * (1 + 1e-6) + 1e-9


def _filter_scenario():
    return load_scenario(
        "crossing",
        {
            "swarms[*].safety": "filter",
            "simulation.safety_grid": 15,
            "simulation.safety_preset": "low",
            "simulation.duration": 1.0,
        },
    )


def test_warm_cache_solves_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path))
    sc = _filter_scenario()
    _, cold = build(sc)
    # V, C and the nominal V₀ (the same game with the other holding its course)
    names = sorted(p.name.split("-")[0] for p in tmp_path.glob("*.npz"))
    assert names == ["conflict", "domain", "domain"]

    def no_solve(*args, **kwargs):
        raise AssertionError("a warm cache must not solve a table")

    monkeypatch.setattr(cache_mod, "victory_domain", no_solve)
    monkeypatch.setattr(cache_mod, "conflict", no_solve)
    _, warm = build(sc)
    np.testing.assert_array_equal(
        warm.safety_tables.tables[0].conflict, cold.safety_tables.tables[0].conflict
    )
    np.testing.assert_array_equal(
        warm.safety_tables.tables[0].victory.values, cold.safety_tables.tables[0].victory.values
    )
    np.testing.assert_array_equal(
        warm.safety_tables.tables[0].nominal.values, cold.safety_tables.tables[0].nominal.values
    )


def test_corrupt_conflict_table_is_recomputed(tmp_path, monkeypatch):
    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path))
    sc = _filter_scenario()
    _, first = build(sc)
    (c_file,) = tmp_path.glob("conflict-*.npz")
    c_file.write_bytes(c_file.read_bytes()[:100])  # truncated
    _, again = build(sc)
    np.testing.assert_array_equal(
        again.safety_tables.tables[0].conflict, first.safety_tables.tables[0].conflict
    )


def test_unwritable_cache_warns_and_goes_on(tmp_path, monkeypatch):
    blocked = tmp_path / "file-not-folder"
    blocked.write_text("x")
    monkeypatch.setenv("SWARMGUARD_CACHE", str(blocked / "cache"))
    spec = table_spec(_filter_scenario())
    with pytest.warns(CacheWarning, match="cannot be written") as caught:
        tables = pair_tables(spec)
    assert tables.conflict.shape == (15, 15, 15)
    assert math.isfinite(float(tables.victory.values.min()))
    # one warning for the folder, not one per table written
    assert len([w for w in caught if issubclass(w.category, CacheWarning)]) == 1
    with pytest.warns(CacheWarning) as caught:
        build(_filter_scenario())
    assert len([w for w in caught if issubclass(w.category, CacheWarning)]) == 1


def _two_speed_scenario(**extra):
    raw = {
        "name": "two-speeds",
        "simulation": {"duration": 1.0, "planar": True, "safety_grid": 15},
        "swarms": [
            {"name": "fast", "count": 3, "center": [0.0, 0.0, 100.0], "spread": 100.0,
             "waypoints": [[3000.0, 0.0, 100.0]], "safety": "filter", "uav": {"speed": 28.0}},
            {"name": "slow", "count": 3, "center": [500.0, 0.0, 100.0], "spread": 100.0,
             "waypoints": [[3000.0, 0.0, 100.0]], "safety": "filter", "uav": {"speed": 15.0}},
        ],
        **extra,
    }  # fmt: skip
    from swarmguard.scenario.load import parse_scenario

    return parse_scenario(raw, "test")


def test_every_sensed_pair_has_the_table_of_its_two_airframes(tmp_path, monkeypatch):
    # issue 11: one table for a single speed pair matched neither swarm of an overtaking encounter
    from swarmguard.scenario.world import airframes, table_specs

    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path))
    sc = _two_speed_scenario(
        intruders=[{"name": "far", "start": [0.0, 10000.0, 100.0], "heading_deg": 90.0,
                    "speed": 40.0}]
    )  # fmt: skip
    labels, index = airframes(sc)
    assert [lab[0] for lab in labels] == [15.0, 28.0, 40.0]
    np.testing.assert_array_equal(index, [1, 1, 1, 0, 0, 0, 2])
    specs, _ = table_specs(sc)
    assert sorted(specs) == [
        (0, 0),
        (0, 1),
        (0, 2),
        (1, 0),
        (1, 1),
        (1, 2),
    ]  # intruders never filter
    for (a, b), spec in specs.items():
        assert (spec.va, spec.vb) == (labels[a][0], labels[b][0])
    _, params = build(sc)
    tset = params.safety_tables
    np.testing.assert_array_equal(params.safety_airframe, index)
    assert (tset.pair[2] == -1).all() and len(tset.tables) == 6
    for (a, b), spec in specs.items():
        assert tset.table(a, b).dynamics.va == spec.va and tset.table(a, b).dynamics.vb == spec.vb


def test_the_box_holds_the_unavoidable_set_of_a_faster_other(tmp_path, monkeypatch):
    # a faster other reaches further behind and to the side than the first-guess box: the box is
    # grown until V > 0 on every face, so no pair that can be caught is freed as "off the table"
    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path))
    tab = pair_tables(TableSpec(va=15.0, ua=0.5, vb=28.0, ub=0.667, radius=5.0, n=21))
    v = tab.victory.values
    assert min(v[0].min(), v[-1].min(), v[:, 0].min(), v[:, -1].min()) > 0.0


@settings(max_examples=80, deadline=None)
@given(
    va=st.floats(1, 200),
    vb=st.floats(1, 200),
    ua=st.floats(0.01, 2.0),
    ub=st.floats(0.0, 2.0),
    climb=st.one_of(st.none(), st.floats(0, 30)),
    width=st.floats(0.01, 0.5),
)
def test_a_classed_spec_covers_its_airframes(va, vb, ua, ub, climb, width):
    from swarmguard.safety.tables import classed

    spec = TableSpec(va=va, ua=ua, vb=vb, ub=ub, radius=5.0, climb=climb)
    c = classed(spec, width)
    assert abs(c.va - va) <= c.va_band * (1 + 1e-12) and abs(c.vb - vb) <= c.vb_band * (1 + 1e-12)
    assert c.va_band <= 0.5 * width * c.va + 1e-9  # a class is (1 + w) wide: mid ± about w/2
    assert 0 < c.ua <= ua and c.ub >= ub
    assert (c.climb is None) == (climb is None) and (climb is None or c.climb >= climb)
    assert classed(spec, 0.0) == spec
    # airframes of one class share the spec
    assert classed(replace(spec, va=c.va), width).va == c.va


def test_speed_band_tables_are_conservative_for_every_speed_in_the_bands():
    # the victory domain solved with both speeds as bounded disturbances lies inside the exact
    # victory domain of every constant speed pair in the bands (on the same grid)
    from swarmguard.reach import Grid, victory_domain
    from swarmguard.reach.systems import Air3D, Air3DBands

    g = Grid.from_bounds([-30, -40, 0], [100, 40, 2 * np.pi], (21, 21, 21), (False, False, True))
    band = Air3DBands(va=20, vb=24, u_bound=0.6, d_bound=0.7, va_band=1.0, vb_band=2.0)
    vb_ = victory_domain(g, band, 9.0, 3.0, settings="medium").values
    exact = None
    for va, vb in [(19.0, 22.0), (21.0, 26.0), (20.0, 24.0), (19.5, 25.5)]:
        exact = victory_domain(g, Air3D(va=va, vb=vb, u_bound=0.6, d_bound=0.7), 9.0, 3.0,
                               settings="medium").values  # fmt: skip
        assert not ((vb_ >= 0) & (exact < 0)).any(), (va, vb)
    assert (vb_ < 0).sum() > (exact < 0).sum()  # and strictly larger than one speed pair's


def test_many_speeds_share_few_classed_tables(tmp_path, monkeypatch):
    from swarmguard.scenario import parse_scenario
    from swarmguard.scenario.world import table_specs

    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path))
    swarms = [
        {"name": f"s{i}", "count": 2, "center": [i * 3000.0, 0.0, 100.0], "safety": "filter",
         "uav": {"speed": 20.0 + 0.13 * i}}
        for i in range(12)
    ]  # fmt: skip
    raw = {"name": "speeds", "swarms": swarms, "simulation": {"duration": 1.0}}
    exact, _ = table_specs(parse_scenario(raw, "t"))
    raw["simulation"]["safety_speed_classes"] = 0.1
    grouped, _ = table_specs(parse_scenario(raw, "t"))
    # 20.0-21.4 m/s spans two 10 % classes, and each class at most two turn-rate steps of
    # 0.05 rad/s (the bound falls by about 7 % across a class): at most (2 x 2)^2 tables
    assert len(set(exact.values())) == 144 and len(set(grouped.values())) <= 16
