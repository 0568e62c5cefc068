"""The decision layer's tables: sizing, radius inflation, and the cache (issue 10, claims 2 and 3)."""

from __future__ import annotations

import math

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
    assert sorted(p.name.split("-")[0] for p in tmp_path.glob("*.npz")) == ["conflict", "domain"]

    def no_solve(*args, **kwargs):
        raise AssertionError("a warm cache must not solve a table")

    monkeypatch.setattr(cache_mod, "victory_domain", no_solve)
    monkeypatch.setattr(cache_mod, "conflict", no_solve)
    _, warm = build(sc)
    np.testing.assert_array_equal(warm.safety_tables.conflict, cold.safety_tables.conflict)
    np.testing.assert_array_equal(
        warm.safety_tables.victory.values, cold.safety_tables.victory.values
    )


def test_corrupt_conflict_table_is_recomputed(tmp_path, monkeypatch):
    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path))
    sc = _filter_scenario()
    _, first = build(sc)
    (c_file,) = tmp_path.glob("conflict-*.npz")
    c_file.write_bytes(c_file.read_bytes()[:100])  # truncated
    _, again = build(sc)
    np.testing.assert_array_equal(again.safety_tables.conflict, first.safety_tables.conflict)


def test_unwritable_cache_warns_and_goes_on(tmp_path, monkeypatch):
    blocked = tmp_path / "file-not-folder"
    blocked.write_text("x")
    monkeypatch.setenv("SWARMGUARD_CACHE", str(blocked / "cache"))
    spec = table_spec(_filter_scenario())
    with pytest.warns(CacheWarning, match="cannot be written"):
        tables = pair_tables(spec)
    assert tables.conflict.shape == (15, 15, 15)
    assert math.isfinite(float(tables.victory.values.min()))
