"""The kernels' thread policy (swarmguard.threads): usable cores, the setting API, the work
threshold of the parallel dispatch, the step's serial/parallel tuner and the CLI's --threads."""

from __future__ import annotations

import os

import numpy as np
import pytest

import swarmguard
from swarmguard import _jit, threads
from swarmguard.cli import main


@pytest.fixture
def restore():
    before = (threads.get_threads(), threads.STATE.tune, threads.STATE.min_work)
    yield
    threads.set_threads(before[0], tune=before[1])
    threads.STATE.min_work = before[2]


def _cgroup(tmp_path, v2=None, v1=None):
    tmp_path.mkdir()
    if v2 is not None:
        (tmp_path / "cpu.max").write_text(v2)
    if v1 is not None:
        (tmp_path / "cpu").mkdir()
        (tmp_path / "cpu" / "cpu.cfs_quota_us").write_text(str(v1[0]))
        (tmp_path / "cpu" / "cpu.cfs_period_us").write_text(str(v1[1]))
    return tmp_path


def test_usable_cpus_is_the_affinity_capped_by_the_cgroup_quota(tmp_path):
    affinity = len(os.sched_getaffinity(0))
    assert threads.usable_cpus(tmp_path) == affinity  # no cgroup files: the affinity
    assert threads.usable_cpus(_cgroup(tmp_path / "a", v2="max 100000")) == affinity
    # 1.5 CPUs of quota: one thread (a second would be throttled half the time)
    assert threads.usable_cpus(_cgroup(tmp_path / "b", v2="150000 100000")) == 1
    assert threads.usable_cpus(_cgroup(tmp_path / "c", v2="20000 100000")) == 1  # at least 1
    assert threads.usable_cpus(_cgroup(tmp_path / "d", v1=(50_000, 100_000))) == 1
    assert threads.usable_cpus(_cgroup(tmp_path / "e", v1=(-1, 100_000))) == affinity
    big = _cgroup(tmp_path / "f", v2=f"{100_000 * (affinity + 8)} 100000")
    assert threads.usable_cpus(big) == affinity  # a quota above the affinity does not add cores


@pytest.mark.parametrize("text", ["0", "-2", "two", "1.5"])
def test_a_bad_environment_value_names_the_variable(monkeypatch, text):
    monkeypatch.setenv(threads.ENV, text)
    with pytest.raises(
        ValueError, match=f"SWARMGUARD_THREADS: expected an integer >= 1, got '{text}'"
    ):
        threads._env_threads()


def test_set_threads_checks_and_applies(restore):
    import numba

    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="threads: expected an integer >= 1"):
            threads.set_threads(bad)
    with pytest.raises(ValueError, match="at most"):
        threads.set_threads(threads._POOL + 1)
    assert swarmguard.set_threads(1) == 1 == swarmguard.get_threads() == numba.get_num_threads()
    assert threads.STATE.parallel is False  # one thread: never a parallel launch
    s = threads.settings()
    assert (
        s.threads == 1
        and s.pool == threads._POOL
        and s.layer in ("default", "tbb", "omp", "workqueue")
    )
    assert s.as_dict()["parallel_min_work"] == threads.PARALLEL_MIN_WORK


@_jit.kernel(cost=1, width=1)
def _double(x, nbr, out):
    for i in _jit.prange(x.shape[0]):
        out[i] = 2.0 * x[i] + nbr.shape[1]


def test_the_dispatch_goes_parallel_by_work_not_by_n(restore):
    # fresh kernel: a build that ran has a signature, one that never ran has none
    threads.STATE.parallel = True
    threads.STATE.min_work = 1000
    x = np.arange(100.0)
    out = np.empty(100)
    _double(x, np.zeros((100, 5), np.int64), out)  # 100 x (1 + 5) = 600 < 1000: serial
    assert _double.serial.signatures and not _double.parallel.signatures
    np.testing.assert_array_equal(out, 2.0 * x + 5)
    _double(x, np.zeros((100, 12), np.int64), out)  # same N, 12 neighbours: 1300: parallel
    assert _double.parallel.signatures
    np.testing.assert_array_equal(out, 2.0 * x + 12)
    # the tuner (or one thread) says serial: serial whatever the work; a new argument type makes
    # the build that runs compile a second signature
    threads.STATE.parallel = False
    _double(x.astype(np.float32), np.zeros((100, 13), np.int64), out)
    np.testing.assert_array_equal(out, 2.0 * x + 13)
    assert len(_double.serial.signatures) == 2 and len(_double.parallel.signatures) == 1


def _feed(tuner, serial_s, parallel_s, steps):
    """Run ``steps`` steps through ``tuner``: each a fake time by the setting it was given."""
    picked = []
    for _ in range(steps):
        token = tuner.begin(10**6)
        picked.append(threads.STATE.parallel)
        tuner.end(token, parallel_s if threads.STATE.parallel else serial_s)
    return picked


@pytest.mark.parametrize(
    ("serial_s", "parallel_s", "want"),
    [(2.0, 1.0, True), (1.0, 2.0, False), (1.0, 0.99, False)],  # a tie within 3 %: one thread
)
def test_the_tuner_keeps_the_faster_setting(restore, serial_s, parallel_s, want):
    threads.set_threads(2) if threads._POOL >= 2 else pytest.skip("needs a pool of 2 threads")
    tuner = threads.Tuner(trial=4, period=50)
    picked = _feed(tuner, serial_s, parallel_s, 8)
    assert picked == [True, False] * 4  # the trial alternates, parallel first
    assert tuner.choices() == {(2, (10**6).bit_length()): want}
    assert _feed(tuner, serial_s, parallel_s, 50) == [want] * 50  # kept for the period
    assert _feed(tuner, parallel_s, serial_s, 8) == [True, False] * 4  # then a new trial
    # swapped times: parallel wins only by the margin
    assert tuner.choices()[(2, (10**6).bit_length())] is (serial_s < 0.97 * parallel_s)


def test_the_tuner_leaves_small_steps_and_one_thread_alone(restore):
    tuner = threads.Tuner()
    threads.set_threads(1)
    assert tuner.begin(10**9) is None and threads.STATE.parallel is False
    if threads._POOL >= 2:
        threads.set_threads(2)
        assert tuner.begin(10) is None and threads.STATE.parallel is True  # below the threshold
        threads.set_threads(2, tune=False)
        assert tuner.begin(10**9) is None and threads.STATE.parallel is True
    assert tuner.choices() == {}


def test_cli_threads_option(restore, capsys):
    assert main(["--threads", "1", "scenarios"]) == 0
    assert threads.get_threads() == 1
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["--threads", "0", "scenarios"])
    assert exc.value.code == 2
    assert "--threads: expected a value > 0, got '0'" in capsys.readouterr().err
    assert main(["--threads", str(threads._POOL + 1), "scenarios"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("swarmguard: error: threads: expected at most")


def test_cli_reports_a_bad_environment_value(restore, monkeypatch, capsys):
    monkeypatch.setattr(
        threads, "ENV_ERROR", "SWARMGUARD_THREADS: expected an integer >= 1, got 'x'"
    )
    assert main(["scenarios"]) == 2
    assert capsys.readouterr().err == (
        "swarmguard: error: SWARMGUARD_THREADS: expected an integer >= 1, got 'x'\n"
    )
    assert main(["--threads", "1", "scenarios"]) == 0  # the option overrides the variable


def test_the_environment_sets_the_count_and_the_pool_at_import():
    """In a fresh process: SWARMGUARD_THREADS=1 sizes Numba's pool and the count; a bad value
    leaves the default in force, is reported by set_threads, and the import does not fail."""
    import subprocess
    import sys

    code = (
        "import swarmguard as sg, numba\n"
        "s = sg.threads.settings()\n"
        "print(s.threads, s.pool, numba.config.NUMBA_NUM_THREADS, sg.threads.STATE.parallel)\n"
        "try:\n    sg.set_threads()\nexcept ValueError as e:\n    print('error', e)\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_NUM_THREADS", threads.ENV)}

    def run(value):
        out = subprocess.run(
            [sys.executable, "-c", code], env={**env, threads.ENV: value}, capture_output=True,
            text=True, check=True, timeout=120,
        )  # fmt: skip
        return out.stdout.split("\n")

    assert run("1")[0] == "1 1 1 False"  # one thread: the pool too, and never parallel
    lines = run("zero")
    usable = threads.usable_cpus()
    assert lines[0] == f"{usable} {usable} {usable} {usable > 1}"
    assert lines[1] == "error SWARMGUARD_THREADS: expected an integer >= 1, got 'zero'"
