"""The command line: a run folder on success; exit 2 and nothing written on a user mistake."""

from __future__ import annotations

import json
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

from swarmguard.cli import main
from swarmguard.io import MARKER, write_run
from swarmguard.scenario import build, load_scenario
from swarmguard.simulate import simulate


def test_run_writes_a_complete_folder(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "single-swarm", "--out", str(out), "--duration", "5", "--csv"]) == 0
    names = {p.name for p in out.iterdir()}
    assert names == {
        "trajectories.parquet", "trajectories.csv", "metrics.parquet", "metrics.json",
        "scenario.toml", "trajectories.png", "min_distance.png", "swarm_scale.png", MARKER,
    }  # fmt: skip
    marker = json.loads((out / MARKER).read_text())
    assert marker["kind"] == "run" and marker["version"]
    traj = pq.read_table(out / "trajectories.parquet")
    # 5 s at 0.5 s per frame: 11 frames x 12 UAVs
    assert traj.num_rows == 11 * 12
    assert {"t", "uav", "swarm", "x", "y", "z", "psi", "gamma"} <= set(traj.column_names)
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["n_uav"] == 12 and summary["collision_pair_samples"] == 0
    printed = capsys.readouterr().out
    assert "min separation" in printed and str(out) in printed
    # the resolved scenario re-runs
    again = tmp_path / "again"
    assert main(["run", str(out / "scenario.toml"), "--out", str(again), "--quiet"]) == 0
    t2 = pq.read_table(again / "trajectories.parquet")
    assert t2.column("x").to_pylist() == traj.column("x").to_pylist()


def test_bad_scenario_exits_2_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[[swarms]]\ncount = 3\n[swarms.distances]\nextended = 300.0\nevasion = 350.0\n")
    out = tmp_path / "out"
    assert main(["run", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "swarms[0].distances.evasion" in err and "300.0" in err and "350.0" in err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == [bad]


def test_existing_folder_needs_overwrite_and_a_marker(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["run", "--out", str(out), "--duration", "1", "--quiet"]) == 2
    assert (out / "keep.txt").read_text() == "mine"
    assert "--overwrite" in capsys.readouterr().err
    # not a swarmguard run folder: --overwrite is refused too, and nothing is deleted
    assert main(["run", "--out", str(out), "--duration", "1", "--quiet", "--overwrite"]) == 2
    assert "not a swarmguard run folder" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "mine"
    # a run folder is replaced whole
    run = tmp_path / "real"
    assert main(["run", "--out", str(run), "--duration", "1", "--quiet"]) == 0
    (run / "stale.txt").write_text("old run's")
    assert main(["run", "--out", str(run), "--duration", "1", "--quiet", "--overwrite"]) == 0
    assert not (run / "stale.txt").exists() and (run / MARKER).is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["real", "run"]


def test_failure_while_writing_leaves_nothing(tmp_path):
    sc = load_scenario("single-swarm", {"simulation.duration": 1.0})
    state, params = build(sc)
    run = simulate(state, params, 20)

    def broken_figures(folder):
        raise RuntimeError("disk full")

    out = tmp_path / "run"
    with pytest.raises(RuntimeError):
        write_run(out, run, sc, run.summary(), figures=broken_figures)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "argv",
    [["run", "--seed", "-1"], ["run", "--duration", "0"], ["run", "--bogus"], ["fly"]],
)
def test_bad_options_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "swarmguard: error" in capsys.readouterr().err


def test_scenarios_and_help():
    done = subprocess.run(
        [sys.executable, "-m", "swarmguard", "scenarios"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "single-swarm" in done.stdout and "two-swarms" in done.stdout
    for argv in (["--help"], ["run", "--help"], ["scenarios", "--help"]):
        h = subprocess.run(
            [sys.executable, "-m", "swarmguard", *argv], capture_output=True, text=True
        )
        assert h.returncode == 0 and "usage" in h.stdout


def test_run_with_an_intruder(tmp_path, capsys):
    out = tmp_path / "i"
    assert main(["run", "intruder", "--duration", "3", "--out", str(out)]) == 0
    traj = pq.read_table(out / "trajectories.parquet")
    assert "intruder" in set(traj.column("swarm_name").to_pylist())
    printed = capsys.readouterr().out
    # the intruder is not a swarm: no per-swarm lines for it
    assert "in intruder" not in printed and "of intruder" not in printed
    assert "min separation in" in printed and "final scale of" in printed


def test_run_with_a_mechanism(tmp_path):
    out = tmp_path / "x"
    argv = ["run", "crossing", "--mechanism", "overall", "--duration", "2", "--out", str(out)]
    assert main([*argv, "--quiet"]) == 0
    assert 'mechanism = "overall"' in (out / "scenario.toml").read_text()


def test_experiment_encounter_writes_table_and_figures(tmp_path, capsys):
    out = tmp_path / "enc"
    assert main(["experiment", "encounter", "--encounters", "intruder", "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"encounter.csv", "encounter.md", "encounter.json"} <= names
    assert {"fig3_4_trajectories.png", "fig5a_min_distance.png", "fig5b_swarm_scale.png"} <= names
    data = json.loads((out / "encounter.json").read_text())
    assert [r["mechanism"] for r in data["rows"]] == ["none", "overall", "member"]
    assert "| intruder | member |" in capsys.readouterr().out


def test_experiment_rejects_unknown_encounters(tmp_path, capsys):
    out = tmp_path / "enc"
    assert main(["experiment", "encounter", "--encounters", "zigzag", "--out", str(out)]) == 2
    assert "--encounters" in capsys.readouterr().err and not out.exists()


def test_domain_command_writes_sets_and_figures(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "dom"
    argv = ["domain", "--grid", "15", "--preset", "low", "--plot", "--out", str(out)]
    assert main(argv) == 0
    names = {p.name for p in out.iterdir()}
    assert {"domain.csv", "domain.json", "domain_slices.png", "safe_interval.png"} <= names
    rows = json.loads((out / "domain.json").read_text())["rows"]
    vol = {r["set"]: r["volume_fraction"] for r in rows}
    assert 0 < vol["unavoidable"] < vol["conflict (UAV straight)"] < 1
    assert "unavoidable" in capsys.readouterr().out
    # the second run takes the victory domain from the cache
    assert main([*argv, "--overwrite"]) == 0
    assert json.loads((out / "domain.json").read_text())["cache_hit"] is True
    assert main(["domain", "--grid", "5", "--out", str(tmp_path / "bad")]) == 2


def test_filter_run_builds_its_tables_with_progress_first(tmp_path, monkeypatch):
    import swarmguard.safety.tables as tables

    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path / "cache"))
    calls = []
    real = tables.pair_tables

    def spy(spec, cache_dir=None, progress=None, store=None):
        calls.append((spec, progress))
        return real(spec, cache_dir, progress, store)

    monkeypatch.setattr(tables, "pair_tables", spy)
    sc = tmp_path / "f.toml"
    sc.write_text(
        'name = "f"\n[simulation]\nsafety_grid = 11\nsafety_preset = "low"\n'
        '[[swarms]]\ncount = 3\nsafety = "filter"\n'
    )
    out = tmp_path / "r"
    assert main(["run", str(sc), "--out", str(out), "--duration", "1", "--no-figures"]) == 0
    # every pair's tables first with progress; build() then only loads them from the cache
    first = {}
    for spec, progress in calls:
        first.setdefault(spec, progress)
    assert first and all(callable(p) for p in first.values())
    assert any((tmp_path / "cache").iterdir())


def test_hji_progress_spans_successive_solves(capsys):
    from swarmguard.cli import _hji_progress

    with _hji_progress(False, 2.0, "test") as progress:
        for tau in (0.5, 1.0, 2.0, 0.5, 2.0, 1.0):
            progress(tau, 2.0)
    with _hji_progress(True, 2.0, "test") as progress:
        assert progress is None


def test_run_mechanism_and_safety_leave_threat_swarms_alone(tmp_path):
    sc = tmp_path / "threat.toml"
    sc.write_text(
        'name = "threat"\n[simulation]\nduration = 1.0\n'
        "[[swarms]]\ncount = 4\nspread = 100.0\nwaypoints = [[1000.0, 0.0, 100.0]]\n"
        '[[swarms]]\ncount = 1\nspread = 0.0\ncenter = [3000.0, 0.0, 100.0]\nmechanism = "overall"\n'
    )
    out = tmp_path / "out"
    argv = ["run", str(sc), "--mechanism", "member", "--safety", "off", "--out", str(out)]
    assert main([*argv, "--quiet", "--no-figures"]) == 0
    written = load_scenario(out / "scenario.toml")
    assert [s.mechanism for s in written.swarms] == ["member", "overall"]
    assert [s.safety for s in written.swarms] == ["off", "off"]
    helptext = subprocess.run(
        [sys.executable, "-m", "swarmguard", "run", "--help"], capture_output=True, text=True
    ).stdout
    assert "--safety" in helptext and "one-member" in helptext


def test_experiment_encounters_tiny_run_and_bad_input(tmp_path, capsys):
    out = tmp_path / "enc"
    argv = ["experiment", "encounters", "--family", "alone", "--n", "1", "--out", str(out)]
    assert main([*argv, "--mechanisms", "none", "--safety", "off", "--quiet"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"encounters.csv", "encounters.md", "encounters.json", "encounters_rates.png",
            "encounters_worst.png"} <= names  # fmt: skip
    data = json.loads((out / "encounters.json").read_text())
    assert data["rows"][0]["encounters"] == 1 and data["rows"][0]["family"] == "alone"
    assert len(data["per_encounter"]) == 1
    for bad in (["--family", "spirals"], ["--family", "alone", "--mechanisms", "evade"],
                ["--family", "alone", "--safety", "on"]):  # fmt: skip
        bad_out = tmp_path / "bad"
        assert main(["experiment", "encounters", *bad, "--out", str(bad_out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "expected" in err
        assert not bad_out.exists()


def _summary(**changes) -> dict:
    base = {
        "n_uav": 13, "duration_s": 3.0, "min_separation_within_m": [20.0],
        "min_separation_across_m": 50.0, "collision_pair_samples": 0, "final_scale_m": [30.0],
        "mean_heading_change_rad": 0.1, "wall_time_s": 0.5, "n_member_swarms": 1,
        "knn_truncated_max": 0, "knn_truncated_samples": 0, "off_table_pair_samples": 0,
    }  # fmt: skip
    return {**base, **changes}


@pytest.mark.parametrize("final", [[30.0], [30.0, 0.0]])  # members only, or every group (older)
def test_summary_lists_member_swarms_only_and_truncations_when_not_zero(final):
    from swarmguard.cli import _summary_table

    text = _summary_table(_summary(final_scale_m=final), ["swarm", "intruder"])
    assert "final scale of swarm" in text and "min separation in swarm" in text
    assert "intruder" not in text
    assert "k neighbours" not in text and "off the safety tables" not in text
    text = _summary_table(
        _summary(knn_truncated_max=4, knn_truncated_samples=7, off_table_pair_samples=2),
        ["swarm", "intruder"],
    )
    lines = text.splitlines()
    assert any("k neighbours" in x and x.endswith(" 4") for x in lines)
    assert any("k-NN truncation" in x and x.endswith(" 7") for x in lines)
    assert any("off the safety tables" in x and x.endswith(" 2") for x in lines)


def test_domain_budget_uses_the_solvers_rate_on_the_experiments_grid(monkeypatch, tmp_path):
    import numpy as np

    from swarmguard import budget
    from swarmguard.experiments import domain as dm
    from swarmguard.reach import Air3D

    dyn = Air3D(va=7.0, vb=3.0, u_bound=0.5, d_bound=1.5)
    g = dm.domain_grid(4.0, 21)
    solver = float((dyn.partial_max(g.states) / g.spacing).sum(-1).max())  # as reach.solver has it
    rate = dm.solver_rate(dyn, 4.0, 21)
    assert 0.97 * solver <= rate <= 1.1 * solver  # an estimate, from above but for the sampling
    seen = {}
    real = budget.domain_cost

    def spy(n, key="--grid", horizon=None, rate=0.0):
        seen["rate"] = rate
        raise budget.BudgetError("--grid", n, "stop here")

    monkeypatch.setattr(budget, "domain_cost", spy)
    argv = ["domain", "--speed-a", "7", "--speed-b", "3", "--turn-a", "0.5", "--turn-b", "1.5",
            "--radius", "4", "--grid", "21", "--out", str(tmp_path / "d")]  # fmt: skip
    assert main(argv) == 2
    assert seen["rate"] == rate
    assert real is not spy and np.isfinite(seen["rate"])


def test_domain_takes_both_solved_tables_from_the_cache(monkeypatch, tmp_path):
    import swarmguard.reach.cache as cache
    from swarmguard.experiments import domain as dm

    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path / "cache"))
    first = dm.compute(5.0, 5.0, 1.0, 1.0, 5.0, 1.0, 15, "low")
    assert not first.cache_hit
    assert [p.name.split("-")[0] for p in sorted((tmp_path / "cache").iterdir())] == [
        "conflict", "domain",
    ]  # fmt: skip

    def no_solve(*args, **kwargs):
        raise AssertionError("solved again despite the cache")

    monkeypatch.setattr(cache, "conflict", no_solve)
    monkeypatch.setattr(cache, "victory_domain", no_solve)
    again = dm.compute(5.0, 5.0, 1.0, 1.0, 5.0, 1.0, 15, "low")
    assert again.cache_hit
    for name, values in first.values.items():
        assert (again.values[name] == values).all(), name
