"""``swarmguard experiment baselines`` at small sizes: its table holds every method, the same
encounters for each; bad options are one line and exit 2."""

from __future__ import annotations

import json

import pytest

from swarmguard.cli import main
from swarmguard.experiments import baselines as bl


def test_baselines_writes_its_table_with_every_controller(tmp_path, capsys):
    out = tmp_path / "bl"
    code = main([
        "experiment", "baselines", "--out", str(out), "--builtin", "intruder",
        "--max-duration", "3", "--families", "", "--sizes", "2,3", "--max-n-mpc", "9",
        "--quiet",
    ])  # fmt: skip
    assert code == 0
    data = json.loads((out / "baselines.json").read_text())
    rows = data["rows"]
    assert {r["method"] for r in rows} == set(bl.METHODS)
    cases = {(r["set"], r["case"]) for r in rows}
    assert cases == {("builtin", "intruder"), ("super", "N=2"), ("super", "N=3")}
    for case in cases:  # every method flew every case (the MPC: at most --max-n-mpc UAVs)
        got = {r["method"] for r in rows if (r["set"], r["case"]) == case}
        assert got == set(bl.METHODS)
    for r in rows:
        assert r["decision_median_ms"] > 0 and r["collision_pairs"] >= 0
    assert {t["method"] for t in data["totals"]} == set(bl.METHODS)
    for name in ("baselines.md", "baselines.csv", "baselines_safety.png", "baselines_super.png"):
        assert (out / name).is_file()


def test_super_conflict_is_the_same_for_every_method_and_seeded():
    a, b = bl.super_conflict(5, seed=1), bl.super_conflict(5, seed=1)
    assert a == b and a != bl.super_conflict(5, seed=2)
    starts = {m: [s["center"] for s in bl.scenario_for(a, m).model_dump()["swarms"]]
              for m in bl.METHODS}  # fmt: skip
    assert all(v == starts["orca"] for v in starts.values())
    # each UAV's waypoint is its antipode
    for s in a["swarms"]:
        assert s["waypoints"][0][:2] == pytest.approx([-s["center"][0], -s["center"][1]])


@pytest.mark.parametrize(
    ("option", "value"),
    [("--methods", "orca,pid"), ("--sizes", "1,2"), ("--families", "3d"), ("--builtin", "x")],
)
def test_baselines_refuses_bad_options(tmp_path, capsys, option, value):
    out = tmp_path / "bl"
    assert main(["experiment", "baselines", "--out", str(out), option, value, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and option in err and not out.exists()
