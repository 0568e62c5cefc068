"""The sweep engine (issue 13): studies, the Dask engine, the Parquet store, restarts and kills.

The cluster tests start a real ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1
and reach them by address, as a user's cluster would be reached.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from swarmguard import sweep
from swarmguard.cli import main
from swarmguard.metrics import stable_scale
from swarmguard.scenario import ScenarioError
from test_io import _default_sigint

BIN = Path(sys.executable).parent
#: columns that differ between two runs of the same case (when and where it ran)
RUN_COLUMNS = ["wall_time_s", "worker", "numba_threads", "finished_at"]

STUDY = """\
name = "small"
scenario = "single-swarm"
seeds = 2
measure = "scale"

[set]
"simulation.duration" = {duration}   # a comment the case keys ignore

[measure_options]
window = 2.0

[grid]
cohesion = {{ key = "swarms[0].weights.cohesion", values = [0.2, 1.0] }}
"""


def write_study(folder: Path, duration: float = 5.0, name: str = "study.toml", extra: str = ""):
    path = folder / name
    path.write_text(STUDY.format(duration=duration) + extra)
    return path


def results(out: Path) -> pd.DataFrame:
    df = sweep.load_results(out)
    return df.drop(columns=RUN_COLUMNS).sort_values("case_id").reset_index(drop=True)


# -------------------------------------------------------------------------------------------------
# studies


def test_a_study_crosses_its_list_grid_and_seeds_with_keys_of_meaning(tmp_path):
    raw = {
        "scenario": "single-swarm",
        "seeds": [3, 5],
        "set": {"simulation.duration": 5.0},
        "grid": {
            "cohesion": {"key": "swarms[0].weights.cohesion", "range": [0.0, 1.0, 3]},
            "swarms[*].weights.homing": [1.0, 2.0],
        },
        "cases": [{"label": "slow", "swarms[0].uav.speed": 15.0}, {"label": "fast"}],
    }
    st = sweep.study_from_dict(raw)
    assert len(st) == 2 * 3 * 2 * 2
    assert st.axes["cohesion"] == [0.0, 0.5, 1.0] and st.axes["seed"] == [3, 5]
    assert st.cases[0].id == "label=slow,cohesion=0.0,swarms[*].weights.homing=1.0,seed=3"
    assert len({c.key for c in st.cases}) == len(st)  # every case means something else
    assert st.cases[0].payload["scenario"]["swarms"][0]["uav"]["speed"] == 15.0
    assert st.cases[-1].payload["scenario"]["swarms"][0]["weights"]["homing"] == 2.0
    # the key is the meaning: the same overrides written otherwise give the same keys
    same = sweep.study_from_dict({**raw, "set": {"simulation.duration": 5}})
    assert [c.key for c in same.cases] == [c.key for c in st.cases]
    moved = sweep.study_from_dict({**raw, "set": {"simulation.duration": 6.0}})
    assert not {c.key for c in moved.cases} & {c.key for c in st.cases}
    # the base scenario is read once and copied per case: each case is what loading the scenario
    # with its own overrides gives, and no case's overrides leak into the next one's
    from swarmguard.scenario import load_scenario

    for c in (st.cases[0], st.cases[7], st.cases[-1]):
        over = {"simulation.duration": 5.0, "simulation.seed": c.params["seed"],
                "swarms[0].weights.cohesion": c.params["cohesion"],
                "swarms[*].weights.homing": c.params["swarms[*].weights.homing"]}  # fmt: skip
        if c.params["label"] == "slow":
            over["swarms[0].uav.speed"] = 15.0
        alone = load_scenario("single-swarm", over).model_dump(mode="json", exclude={"defaults"})
        assert c.payload["scenario"] == alone


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"seeds": 0}, "seeds"),
        ({"grid": {"cohesion": {"key": "swarms[0].weights.cohesion"}}}, "grid.cohesion"),
        ({"grid": {"swarms[0].weights.cohesion": [-1.0]}}, "swarms[0].weights.cohesion"),
        ({"grid": {"swarms[0].weights.cohesio": [1.0]}}, "swarms[0].weights.cohesio"),
        ({"measure": "nope"}, "measure"),
        ({"measure": "scale", "measure_options": {"windw": 3.0}}, "measure_options.windw"),
        ({"sweeps": 3}, "sweeps"),
    ],
)
def test_a_bad_study_names_its_key(change, key):
    raw = {"scenario": "single-swarm", "set": {"simulation.duration": 5.0}, **change}
    with pytest.raises(ScenarioError) as exc:
        sweep.study_from_dict(raw)
    assert exc.value.key == key


def cli(argv) -> int:
    """``main(argv)``'s exit status, argparse's exits included."""
    try:
        return main([str(a) for a in argv])
    except SystemExit as exc:
        return exc.code


def test_bad_study_input_is_one_line_and_exit_2_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(STUDY.format(duration=5.0).replace("0.2, 1.0", "0.2, -1.0"))
    good = write_study(tmp_path)
    out = tmp_path / "out"
    for argv, words in [
        (["sweep", bad, "--out", out], "swarms[0].weights.cohesion: expected a number >= 0"),
        (["sweep", tmp_path / "missing.toml", "--out", out], "a readable UTF-8 TOML file"),
        (["sweep", good, "--out", out, "--scheduler", "nowhere"], "expected an address"),
        (["sweep", good, "--out", out, "--workers", "0"], "expected a value > 0"),
        (["sweep", good, "--out", tmp_path / "study.toml"], "expected a folder, found a file"),
    ]:
        assert cli(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("swarmguard: error:"), err
        assert words in err and "Traceback" not in err
        assert not out.exists()


# -------------------------------------------------------------------------------------------------
# the stable scale


def test_stable_scale_of_a_steady_ring_a_growing_one_and_a_weaving_one():
    t = np.arange(0.0, 20.01, 0.5)
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang), 0 * ang], axis=1)
    steady = 50.0 * ring[None] + np.array([[[1.0, 2.0, 3.0]]]) * t[:, None, None]
    psi = np.zeros((t.size, 8))
    r = stable_scale(t, steady, psi, window=5.0)
    assert r.scale == pytest.approx(50.0) and r.settled and r.settle_time == 0.0
    assert r.spread == pytest.approx(0.0, abs=1e-12) and r.weave == 0.0
    growing = (10.0 + 5.0 * t)[:, None, None] * ring[None]
    g = stable_scale(t, growing, psi, window=5.0, tolerance=0.1)
    assert not g.settled and g.scale == pytest.approx(np.mean(10 + 5 * t[t >= 15]))
    # settling: 100 m, then 50 m from t = 8 s on: settled, at 8 s
    step = np.where(t < 8, 100.0, 50.0)[:, None, None] * ring[None]
    s = stable_scale(t, step, psi, window=5.0)
    assert s.settled and s.settle_time == 8.0 and s.scale == pytest.approx(50.0)
    # a weave of +-0.1 rad each half-second: |psi'| = 0.4 rad/s
    weave = np.where(np.arange(t.size) % 2 == 0, 0.1, -0.1)[:, None] * np.ones((1, 8))
    assert stable_scale(t, steady, weave, window=5.0).weave == pytest.approx(0.4)


# -------------------------------------------------------------------------------------------------
# the engine: same results in a loop, on a local cluster and on a real cluster


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A real Dask cluster: ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1."""
    from distributed import Client

    folder = tmp_path_factory.mktemp("dask")
    info = folder / "scheduler.json"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "cwd": folder}
    procs = [
        subprocess.Popen(
            [
                BIN / "dask",
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                info,
            ],
            start_new_session=True,
            **quiet,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not info.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        workers = [
            subprocess.Popen(
                [
                    BIN / "dask",
                    "worker",
                    address,
                    "--nthreads",
                    "1",
                    "--no-nanny",
                    "--host",
                    "127.0.0.1",
                    "--no-dashboard",
                ],
                start_new_session=True,
                **quiet,
            )
            for _ in range(2)
        ]
        procs += workers
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield address, workers
    finally:
        for p in reversed(procs):  # our own processes, by their handles
            if p.poll() is None:
                p.kill()
        for p in procs:
            p.wait()


def test_same_results_in_a_loop_on_a_local_cluster_and_on_a_real_cluster(tmp_path, cluster):
    address, _ = cluster
    study = sweep.load_study(write_study(tmp_path))
    sweep.run_study(study, tmp_path / "serial", scheduler="serial")
    sweep.run_study(study, tmp_path / "local", workers=2)
    rc = main(["sweep", str(tmp_path / "study.toml"), "--out", str(tmp_path / "remote"),
               "--scheduler", address, "--quiet"])  # fmt: skip
    assert rc == 0
    # workers that do not write to the store: one case per task, written by this process
    sweep.run_study(study, tmp_path / "client", scheduler=address, worker_writes=False)
    parts = list((tmp_path / "client" / "cases").glob("*.parquet"))
    assert parts and all("-client-" in p.name for p in parts)  # written here, not by a worker
    loop = results(tmp_path / "serial")
    assert (loop["status"] == "ok").all() and len(loop) == 4
    assert loop["stable_scale_m"].between(50, 300).all()
    for other in ("local", "remote", "client"):
        pd.testing.assert_frame_equal(results(tmp_path / other), loop)  # bit for bit
    # and the workers ran their kernels on one thread each, both worker processes working
    for other in ("local", "remote"):
        df = sweep.load_results(tmp_path / other)
        assert (df["numba_threads"] == 1).all() and df["worker"].nunique() == 2
    ds = sweep.load_dataset(tmp_path / "remote")
    assert dict(ds.sizes) == {"cohesion": 2, "seed": 2}
    assert ds["stable_scale_m"].sel(cohesion=1.0, seed=1).item() == pytest.approx(
        loop.set_index("case_id").loc["cohesion=1.0,seed=1", "stable_scale_m"]
    )


def test_one_local_worker_runs_in_this_process_with_the_loops_results(tmp_path):
    import swarmguard
    from swarmguard import threads

    study = sweep.load_study(write_study(tmp_path, duration=3.0))
    before = threads.STATE.threads
    if threads._POOL >= 2:  # this process's kernels on two threads: the worker must give it back
        swarmguard.set_threads(2)
    try:
        mine = threads.STATE.threads
        sweep.run_study(study, tmp_path / "serial", scheduler="serial")
        sweep.run_study(study, tmp_path / "one", workers=1)
        assert threads.STATE.threads == mine  # the worker's one thread was not kept
        sweep.run_study(study, tmp_path / "two", workers=2)
    finally:
        swarmguard.set_threads(before)
    loop = results(tmp_path / "serial")
    assert (loop["status"] == "ok").all() and len(loop) == 4
    for other in ("one", "two"):
        pd.testing.assert_frame_equal(results(tmp_path / other), loop)  # bit for bit
    one, two = sweep.load_results(tmp_path / "one"), sweep.load_results(tmp_path / "two")
    here = f"{os.uname().nodename}:{os.getpid()}"
    assert (one["worker"] == here).all() and (one["numba_threads"] == 1).all()
    assert here not in set(two["worker"]) and (two["numba_threads"] == 1).all()


#: cases begun by _slow, in this process (the in-process worker's thread is this process's)
_BEGUN: list[str] = []


def _slow(payload):
    _BEGUN.append(payload)
    time.sleep(0.1)
    return {"value": 1.0}


def test_an_in_process_batch_stops_between_cases_once_its_client_has_stopped():
    class Stop(Exception):
        pass

    def stop(key, res):
        raise Stop  # the client stops when the first batch's results arrive (as on Ctrl-C)

    _BEGUN.clear()
    items = [(str(i), str(i)) for i in range(60)]  # tasks of 20 cases of 0.1 s, two handed out
    with pytest.raises(Stop):
        sweep.map_cases(_slow, items, stop, scheduler=None, workers=1, batch=20)
    begun = len(_BEGUN)
    time.sleep(0.5)  # a batch that ran on would begin about 5 more cases meanwhile
    assert 20 <= len(_BEGUN) == begun <= 22  # the second task began at most a case or two


def _by_key(out: Path) -> dict[str, list[dict]]:
    """case key -> every row the store holds for it (two would be a duplicate)."""
    found: dict[str, list[dict]] = {}
    for row in sweep.stored_rows(out):
        found.setdefault(row["case_key"], []).append(row)
    return found


def test_a_worker_killed_mid_batch_loses_no_finished_case_and_duplicates_nothing(tmp_path, cluster):
    address, workers = cluster
    study = sweep.load_study(write_study(tmp_path, duration=25.0))  # 4 cases of ~0.3 s
    out = tmp_path / "store"
    counts: dict = {}
    errors: list = []

    def run():
        try:  # all four cases in one task: the kill comes in the middle of a batch
            counts.update(sweep.run_study(study, out, scheduler=address, batch=4))
        except Exception as exc:  # reported below, not swallowed
            errors.append(exc)

    thread = threading.Thread(target=run)
    thread.start()
    deadline = time.monotonic() + 60
    while not sweep.stored_rows(out) and time.monotonic() < deadline:
        time.sleep(0.02)
    rows = sweep.stored_rows(out)
    pid = int(rows[0]["worker"].rsplit(":", 1)[1])  # the worker running the batch
    victim = next(w for w in workers if w.pid == pid)  # one of this test's own processes
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    before = {r["case_key"]: r for r in sweep.stored_rows(out)}
    thread.join(120)
    assert not errors and counts["computed"] == 4
    assert 1 <= len(before) < 4, "the kill came too late to test a batch cut in its middle"
    found = _by_key(out)
    assert sorted(found) == sorted(c.key for c in study.cases)
    assert all(len(v) == 1 for v in found.values())  # each case once
    for key, row in before.items():  # the cases finished before the kill were kept, not redone
        assert found[key][0]["worker"] == row["worker"] == rows[0]["worker"]
        assert found[key][0]["finished_at"] == row["finished_at"]
    assert {r[0]["worker"] for k, r in found.items() if k not in before} != {rows[0]["worker"]}
    df = results(out)
    assert (df["status"] == "ok").all()
    sweep.run_study(study, tmp_path / "serial", scheduler="serial")
    pd.testing.assert_frame_equal(df, results(tmp_path / "serial"))
    assert not list((out / "cases").glob(".journal-*"))  # every batch closed into Parquet


def test_batch_sizes_follow_the_cost_of_a_case_and_shrink_at_the_end():
    from swarmguard.sweep.engine import MAX_BATCH, batch_size

    assert batch_size([], 1000, 2) == 1  # nothing measured yet
    assert batch_size([0.017] * 10, 1000, 2) == 29  # 0.5 s of 17 ms cases
    assert batch_size([0.017] * 10, 40, 2) == 10  # the last cases: 40 / (2 x 2 workers)
    assert batch_size([2.0, 3.0, 1.0], 1000, 2) == 1  # long cases: one per task
    assert batch_size([1e-5] * 5, 10**6, 1) == MAX_BATCH
    assert batch_size([0.01, 0.01, 5.0], 1000, 1) == 50  # the median: one slow case is not the rule


def test_the_in_process_worker_gets_longer_tasks_than_worker_processes():
    from types import SimpleNamespace

    from swarmguard.sweep.engine import IN_PROCESS_TASK_SECONDS, TASK_SECONDS, task_seconds

    assert IN_PROCESS_TASK_SECONDS > TASK_SECONDS
    assert task_seconds(SimpleNamespace(in_process=True)) == IN_PROCESS_TASK_SECONDS
    assert task_seconds(SimpleNamespace(in_process=False)) == TASK_SECONDS
    assert task_seconds(None) == TASK_SECONDS  # a cluster at an address: its workers can die


def _fails_on_seed_1(payload):
    if payload["scenario"]["simulation"]["seed"] == 1:
        raise RuntimeError("this case cannot be flown")
    return sweep.run_case(payload)


def test_a_batch_whose_middle_case_raises_records_it_and_runs_the_rest(tmp_path):
    import cloudpickle

    path = write_study(tmp_path, duration=2.0)
    path.write_text(path.read_text().replace("seeds = 2", "seeds = 3").replace("0.2, 1.0", "0.2"))
    study = sweep.load_study(path)  # seeds 0, 1, 2: one task of three, its middle one fails
    this = sys.modules[__name__]
    cloudpickle.register_pickle_by_value(this)  # the workers cannot import the tests
    try:
        counts = sweep.run_study(study, tmp_path / "s", workers=1, fn=_fails_on_seed_1, batch=3)
    finally:
        cloudpickle.unregister_pickle_by_value(this)
    assert counts == {"cases": 3, "skipped": 0, "computed": 3, "failed": 1}
    df = results(tmp_path / "s")
    assert list(df["status"]) == ["ok", "error", "ok"]
    assert df["error"][1].startswith("RuntimeError: this case cannot be flown")
    assert df["stable_scale_m"][[0, 2]].notna().all() and np.isnan(df["stable_scale_m"][1])
    assert len(list((tmp_path / "s" / "cases").glob("*.parquet"))) == 1  # one file, the batch's
    # a restart computes the failed case again (here it fails again) and only it
    again = sweep.run_study(study, tmp_path / "s", scheduler="serial", fn=_fails_on_seed_1)
    assert again == {"cases": 3, "skipped": 2, "computed": 1, "failed": 1}
    assert len(sweep.load_results(tmp_path / "s")) == 3


# -------------------------------------------------------------------------------------------------
# nothing lost: kills, restarts, failing cases, changed studies


def _files(out: Path) -> dict[str, tuple]:
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in (out / "cases").glob("*")}


@pytest.mark.parametrize(
    ("where", "sig"),
    [
        (["--scheduler", "serial"], signal.SIGKILL),  # a real kill: no handler runs
        (["--workers", "1"], signal.SIGKILL),  # the one local worker, a thread of the sweep
        (["--workers", "1"], signal.SIGINT),  # Ctrl-C: the engine stops, the worker's batch too
    ],
    ids=["serial-kill", "in-process-kill", "in-process-ctrl-c"],
)
def test_a_sweep_killed_midway_restarts_without_recomputing(tmp_path, where, sig):
    path = write_study(tmp_path, duration=20.0)
    path.write_text(path.read_text().replace("seeds = 2", "seeds = 4"))  # 8 cases of ~0.2 s
    out = tmp_path / "store"
    argv = [BIN / "swarmguard", "sweep", path, "--out", out, *where, "--quiet"]
    proc = subprocess.Popen(
        argv, start_new_session=True, stderr=subprocess.DEVNULL, preexec_fn=_default_sigint
    )  # a background shell job inherits SIGINT ignored: the child's Ctrl-C is the default one
    deadline = time.monotonic() + 120
    while len(sweep.stored_rows(out)) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    os.killpg(proc.pid, sig)
    t0 = time.monotonic()
    rc = proc.wait(60)
    if sig == signal.SIGINT:  # said, and exited at once: no worker left running a batch
        assert rc == 130 and time.monotonic() - t0 < 10
    before = {r["case_key"]: r for r in sweep.stored_rows(out)}
    assert 2 <= len(before) < 8, "the kill came too late to test a restart"
    done = subprocess.run(argv[:-1], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{len(before)} finished before, {8 - len(before)} computed, 0 failed" in done.stdout
    found = _by_key(out)
    assert sorted(found) == sorted(c.key for c in sweep.load_study(path).cases)
    assert all(len(v) == 1 for v in found.values())  # each case once
    for key, row in before.items():  # the finished cases were kept as they were, not recomputed
        assert found[key][0] == row
    assert not list((out / "cases").glob(".journal-*"))  # the open batch folded into Parquet
    df = sweep.load_results(out)
    assert (df["status"] == "ok").all() and df["case_key"].is_unique


def _flaky(payload):
    if payload == "bad":
        raise RuntimeError("this case cannot be flown")
    return {"value": float(len(payload))}


def test_a_failing_case_is_recorded_and_the_others_go_on():
    res = sweep.map_cases(_flaky, [("a", "xx"), ("b", "bad"), ("c", "xyz")], scheduler="serial")
    assert res["a"]["metrics"] == {"value": 2.0} and res["c"]["metrics"] == {"value": 3.0}
    assert res["b"]["status"] == "error"
    assert res["b"]["error"].startswith("RuntimeError: this case cannot be flown")


def test_a_changed_study_is_refused_and_an_unchanged_one_resumes(tmp_path, capsys):
    path = write_study(tmp_path)
    out = tmp_path / "store"
    assert main(["sweep", str(path), "--out", str(out), "--scheduler", "serial", "--quiet"]) == 0
    first = _files(out)
    # a comment and the layout do not change what a case means: nothing is recomputed
    path.write_text(path.read_text().replace("# a comment", "#  another comment"))
    assert main(["sweep", str(path), "--out", str(out), "--scheduler", "serial"]) == 0
    assert "4 finished before, 0 computed" in capsys.readouterr().out
    assert _files(out) == first
    # a longer flight changes every case's meaning: refused, one line, exit 2, store untouched
    write_study(tmp_path, duration=6.0)
    assert main(["sweep", str(path), "--out", str(out), "--scheduler", "serial"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "the study changed" in err and "--overwrite" in err
    assert _files(out) == first
    # a grid value dropped: the store holds a case the study no longer has
    path.write_text(STUDY.format(duration=5.0).replace("[0.2, 1.0]", "[1.0]"))
    assert main(["sweep", str(path), "--out", str(out), "--scheduler", "serial"]) == 2
    assert "no longer has" in capsys.readouterr().err
    # --overwrite starts again
    write_study(tmp_path, duration=6.0)
    rc = main(["sweep", str(path), "--out", str(out), "--scheduler", "serial", "--overwrite"])
    assert rc == 0 and "0 finished before, 4 computed" in capsys.readouterr().out
    # a folder that is not a store is never taken over
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert main(["sweep", str(path), "--out", str(other), "--scheduler", "serial"]) == 2
    assert (other / "notes.txt").read_text() == "mine"


# -------------------------------------------------------------------------------------------------
# simulation 2 as a command


def test_experiment_scale_writes_fig6_and_the_table_and_resumes(tmp_path, capsys):
    out = tmp_path / "scale"
    argv = ["experiment", "scale", "--out", str(out), "--seeds", "2", "--duration", "6",
            "--window", "3", "--cohesion", "0,2", "--dispersions", "10", "--homings", "1,2",
            "--scheduler", "serial"]  # fmt: skip
    assert main(argv) == 0
    text = capsys.readouterr().out
    # (a) dispersion 10 and (b) homing 1 are the same curve: computed once
    assert "12 cases (8 distinct): 0 finished before, 8 computed, 0 failed" in text
    for name in ("fig6a.png", "fig6b.png", "scale.csv", "scale.md", "best_cohesion.md"):
        assert (out / name).stat().st_size > 0
    payload = json.loads((out / "scale.json").read_text())
    assert len(payload["rows"]) == 3 * 2 and len(payload["best"]) == 3
    assert {r["best_cohesion"] for r in payload["best"]} <= {0.0, 2.0}
    assert main(argv) == 0
    assert "8 finished before, 0 computed" in capsys.readouterr().out
