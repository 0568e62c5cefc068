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
    loop = results(tmp_path / "serial")
    assert (loop["status"] == "ok").all() and len(loop) == 4
    assert loop["stable_scale_m"].between(50, 300).all()
    for other in ("local", "remote"):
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


def test_a_worker_killed_during_a_case_retries_it_and_duplicates_nothing(tmp_path, cluster):
    address, workers = cluster
    study = sweep.load_study(write_study(tmp_path, duration=25.0))  # cases of ~0.3 s
    out = tmp_path / "store"
    counts: dict = {}
    errors: list = []

    def run():
        try:
            counts.update(sweep.run_study(study, out, scheduler=address))
        except Exception as exc:  # reported below, not swallowed
            errors.append(exc)

    thread = threading.Thread(target=run)
    thread.start()
    deadline = time.monotonic() + 60
    while not list((out / "cases").glob("*.parquet")) and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(workers[1].pid, signal.SIGKILL)  # mid-study: the other worker is busy with a case
    workers[1].wait()
    thread.join(120)
    assert not errors and counts["computed"] == 4
    files = sorted(p.stem for p in (out / "cases").glob("*.parquet"))
    assert files == sorted(c.key for c in study.cases)  # each case once
    df = results(out)
    assert len(df) == 4 and set(df["case_key"]) == set(files)
    ok = df["status"] == "ok"
    assert (ok | df["error"].str.contains("KilledWorker")).all()
    sweep.run_study(study, tmp_path / "serial", scheduler="serial")
    ref = results(tmp_path / "serial")
    pd.testing.assert_frame_equal(df[ok], ref[ok])


# -------------------------------------------------------------------------------------------------
# nothing lost: kills, restarts, failing cases, changed studies


def _files(out: Path) -> dict[str, tuple]:
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in (out / "cases").glob("*")}


def test_a_sweep_killed_midway_restarts_without_recomputing(tmp_path):
    path = write_study(tmp_path, duration=20.0)
    path.write_text(path.read_text().replace("seeds = 2", "seeds = 4"))  # 8 cases of ~0.2 s
    out = tmp_path / "store"
    argv = [BIN / "swarmguard", "sweep", path, "--out", out, "--scheduler", "serial", "--quiet"]
    proc = subprocess.Popen(argv, start_new_session=True, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while len(list((out / "cases").glob("*.parquet"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)  # a real kill: no handler runs
    proc.wait()
    before = {k: v for k, v in _files(out).items() if k.endswith(".parquet")}
    assert 2 <= len(before) < 8, "the kill came too late to test a restart"
    done = subprocess.run(argv[:-1], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{len(before)} finished before, {8 - len(before)} computed, 0 failed" in done.stdout
    after = _files(out)
    assert all(after[k] == v for k, v in before.items())  # the finished files were not rewritten
    assert sorted(k for k in after if not k.startswith(".")) == sorted(
        f"{c.key}.parquet" for c in sweep.load_study(path).cases
    )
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
