"""Safety campaigns through the full simulator: pair encounters against adversarial pursuers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from swarmguard.cli import main
from swarmguard.experiments.campaign import PURSUERS, simulator_campaign


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    # one table cache for the whole session, so each table is built once
    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path_factory.getbasetemp() / "safety-cache"))


@pytest.mark.parametrize("pursuer", ["victory", "pursuit"])
def test_filtered_uavs_starting_in_their_victory_domain_are_never_caught(pursuer):
    on = simulator_campaign(200, pursuer, "filter", seed=5, duration=12.0)
    off = simulator_campaign(200, pursuer, "off", seed=5, duration=12.0)
    # the same encounters, all starting inside the victory domain and the conflict set
    np.testing.assert_array_equal(on.start, off.start)
    assert (on.start_value >= 0.5).all() and (on.start_conflict < 0).all()
    assert not on.collided.any(), on.closest.min()
    assert on.closest.min() > on.collision_radius
    assert off.collided.sum() >= 20  # without the filter, the pursuer does catch some
    assert on.class_counts[1:].sum() > 0 and off.class_counts.sum() == 0


def test_three_dimensional_campaign_measures_the_3d_approach_and_stays_safe():
    kw = {"seed": 2, "duration": 8.0}
    on = simulator_campaign(100, "victory", "filter", altitude_gap=40.0, **kw)
    off = simulator_campaign(100, "victory", "off", altitude_gap=40.0, **kw)
    flat = simulator_campaign(100, "victory", "off", **kw)  # the same encounters, in the plane
    np.testing.assert_array_equal(off.start, flat.start)
    np.testing.assert_array_equal(on.dz, off.dz)
    assert np.abs(off.dz).max() > 20.0 and (flat.dz == 0).all()
    # without the filter every pair flies level and the pursuer steers on the horizontal state, so
    # the 3-D tracks are the planar ones lifted by each pair's dz: the closest 3-D approach is the
    # planar one combined with dz (fails if closest were horizontal, or the altitudes drifted)
    np.testing.assert_allclose(off.closest, np.hypot(flat.closest, off.dz), rtol=0, atol=1e-6)
    # the altitude gap saves most of the pairs the pursuer catches in the plane, not all of them...
    assert 0 < off.collided.sum() < flat.collided.sum()
    # ...and the filter saves the rest
    assert not on.collided.any(), on.closest.min()
    assert on.closest.min() > on.collision_radius


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="expected a pursuer in"):
        simulator_campaign(10, "kamikaze")
    with pytest.raises(ValueError, match="expected safety 'filter' or 'off'"):
        simulator_campaign(10, "victory", "on")
    assert set(PURSUERS) == {"victory", "conflict", "pursuit"}


def test_campaign_command_writes_table_and_figures(tmp_path, capsys):
    out = tmp_path / "camp"
    argv = ["experiment", "campaign", "--n", "30", "--pursuers", "pursuit", "--duration", "4"]
    assert main([*argv, "--out", str(out)]) == 0
    rows = json.loads((out / "campaign.json").read_text())["rows"]
    assert [(r["pursuer"], r["safety"]) for r in rows] == [
        ("pursuit", "filter"),
        ("pursuit", "off"),
    ]
    assert all(r["encounters"] == 30 for r in rows)
    for name in ("campaign.csv", "campaign.md", "campaign_closest.png", "campaign_starts.png"):
        assert (out / name).stat().st_size > 0
    assert "pursuit" in capsys.readouterr().out


@pytest.mark.parametrize(
    "extra", [["--pursuers", "kamikaze"], ["--pursuers", ""], ["--altitude-gap", "-3"]]
)
def test_campaign_command_rejects_bad_options(tmp_path, capsys, extra):
    out = tmp_path / "bad"
    try:  # a bad option value is refused by the parser (SystemExit 2) or by the command (2)
        status = main(["experiment", "campaign", "--n", "5", "--out", str(out), *extra])
    except SystemExit as exc:
        status = exc.code
    assert status == 2
    assert not out.exists()
    err = capsys.readouterr().err
    assert "expected" in err and "Traceback" not in err
