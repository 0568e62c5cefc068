"""Nothing lost: run folders never delete what a user made, and bad output targets end in one line
and exit 2. Every test keeps user files beside (or inside) the target and checks they survive."""

from __future__ import annotations

import errno
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from swarmguard import io as sio
from swarmguard.cli import main
from swarmguard.io import MARKER, OutputError

RUN = ["--duration", "1", "--quiet", "--no-figures"]


def _user_files(folder: Path) -> dict[str, str]:
    folder.mkdir(parents=True, exist_ok=True)
    files = {"thesis.tex": "three years of work", "data/raw.csv": "1,2,3"}
    for name, text in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(text)
    return files


def _survive(folder: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        assert (folder / name).read_text() == text, name


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("swarmguard: error: "), err
    assert "Traceback" not in err
    return lines[0]


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


# --- refused targets ------------------------------------------------------------------------------


@pytest.mark.parametrize("target", [".", "..", "./", "sub/.."])
def test_out_current_folder_or_parent_is_refused_and_nothing_deleted(
    tmp_path, monkeypatch, capsys, target
):
    work = tmp_path / "work"
    files = _user_files(work)
    (work / "sub").mkdir()
    monkeypatch.chdir(work)
    assert main(["run", "single-swarm", "--out", target, "--overwrite", *RUN]) == 2
    assert "current folder or one of its parents" in _one_line_error(capsys)
    _survive(work, files)
    assert sorted(p.name for p in work.iterdir()) == ["data", "sub", "thesis.tex"]


def test_out_home_and_root_are_refused(tmp_path, monkeypatch, capsys):
    home = tmp_path / "home"
    files = _user_files(home)
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--out", str(home), "--overwrite", *RUN]) == 2
    assert "home folder" in _one_line_error(capsys)
    _survive(home, files)
    assert main(["run", "--out", "/", "--overwrite", *RUN]) == 2
    assert "refusing" in _one_line_error(capsys)


def test_overwrite_of_a_folder_that_is_not_a_run_is_refused(tmp_path, capsys):
    out = tmp_path / "mine"
    files = _user_files(out)
    assert main(["run", "--out", str(out), "--overwrite", *RUN]) == 2
    assert "not a swarmguard run folder; refusing to overwrite" in _one_line_error(capsys)
    _survive(out, files)
    with pytest.raises(OutputError, match="not a swarmguard run folder"):
        sio.write_rows(out, "t", [{"a": 1}], overwrite=True)
    _survive(out, files)


@pytest.mark.parametrize("name", ["", ".", "..", "../x", "a/b", "a\\\\b", ".hidden"])
def test_unsafe_scenario_names_are_refused_for_the_default_folder(
    tmp_path, monkeypatch, capsys, name
):
    monkeypatch.chdir(tmp_path)
    earlier = tmp_path / "results" / "earlier"
    assert main(["run", "single-swarm", "--out", str(earlier), *RUN]) == 0
    files = _user_files(tmp_path / "results" / "notes")
    sc = tmp_path / "sc.toml"
    sc.write_text(f'name = "{name}"\n[[swarms]]\ncount = 3\n')
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    assert main(["run", str(sc), "--overwrite", *RUN]) == 2
    assert "cannot name a folder" in _one_line_error(capsys)
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before
    assert (earlier / MARKER).is_file()
    _survive(tmp_path / "results" / "notes", files)


def test_symlink_out_is_refused(tmp_path, capsys):
    real = tmp_path / "real"
    files = _user_files(real)
    link = tmp_path / "link"
    link.symlink_to(real)
    assert main(["run", "--out", str(link), "--overwrite", *RUN]) == 2
    assert "symlink" in _one_line_error(capsys)
    _survive(real, files)
    assert link.is_symlink()


def test_proc_and_sys_out_are_refused(capsys):
    for target in ("/proc/swarmguard-test", "/sys/swarmguard-test", "/proc/self/cwd/x"):
        assert main(["run", "--out", target, *RUN]) == 2
        assert "refusing" in _one_line_error(capsys)


def test_read_only_out_is_refused(tmp_path, monkeypatch, capsys):
    parent = tmp_path / "ro"
    files = _user_files(parent)
    if os.geteuid() == 0:  # root writes through permissions: stand in for a read-only mount
        real_access = os.access
        monkeypatch.setattr(
            sio.os, "access", lambda p, mode: False if Path(p) == parent else real_access(p, mode)
        )
    parent.chmod(0o555)
    try:
        assert main(["run", "--out", str(parent / "run"), *RUN]) == 2
        assert "not writable" in _one_line_error(capsys)
    finally:
        parent.chmod(0o755)
    _survive(parent, files)
    assert not (parent / "run").exists()


def test_write_time_file_system_errors_are_one_line(tmp_path, capsys):
    out = tmp_path / "rows"
    files = _user_files(tmp_path / "mine")

    def full(folder):
        raise OSError(errno.ENOSPC, "No space left on device", str(folder / "x.png"))

    with pytest.raises(OutputError, match="No space left"):
        sio.write_rows(out, "t", [{"a": 1.0}], figures=full)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]
    _survive(tmp_path / "mine", files)


# --- locks ----------------------------------------------------------------------------------------


def test_a_second_run_on_a_locked_folder_fails_clearly(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), *RUN]) == 0
    stamp = (out / MARKER).read_text()
    with sio.reserve(out, overwrite=True):  # the first run, still flying
        assert (tmp_path / ".run.lock").read_text().strip() == str(os.getpid())
        done = subprocess.run(
            [sys.executable, "-m", "swarmguard", "run", "--out", str(out), "--overwrite", *RUN],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert done.returncode == 2
        assert done.stderr.count("\n") == 1 and "another swarmguard" in done.stderr
        assert f"held by pid {os.getpid()}" in done.stderr
    assert (out / MARKER).read_text() == stamp  # the first run's folder was not replaced
    assert not (tmp_path / ".run.lock").exists()


_HOLDER = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_CREAT | os.O_RDWR, 0o644)
fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
os.write(fd, f"{os.getpid()}\\n".encode())
print("holding", flush=True)
time.sleep(60)
"""


def test_a_lock_held_by_another_process_makes_the_run_fail_clearly(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), *RUN]) == 0
    stamp, inode = (out / MARKER).read_text(), out.stat().st_ino
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(tmp_path / ".run.lock")], stdout=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "holding"
        assert main(["run", "--out", str(out), "--overwrite", *RUN]) == 2
        line = _one_line_error(capsys)
        assert "another swarmguard" in line and f"held by pid {holder.pid}" in line
        assert (out / MARKER).read_text() == stamp and out.stat().st_ino == inode
        assert (tmp_path / ".run.lock").exists()  # the holder's, left alone
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()
    # the kernel dropped the dead holder's flock: its lock file is taken over
    assert main(["run", "--out", str(out), "--overwrite", *RUN]) == 0
    assert f"stale lock {tmp_path / '.run.lock'} (pid {holder.pid}" in capsys.readouterr().err
    assert out.stat().st_ino != inode  # replaced by the new run
    assert sorted(q.name for q in tmp_path.iterdir()) == ["run"]


def test_a_stale_lock_is_taken_over(tmp_path, capsys):
    out = tmp_path / "run"
    (tmp_path / ".run.lock").write_text(f"{_dead_pid()}\n")
    assert main(["run", "--out", str(out), *RUN]) == 0
    assert "stale lock" in capsys.readouterr().err
    assert (out / MARKER).is_file() and not (tmp_path / ".run.lock").exists()
    # a live pid in a lock file nobody holds does not block either (flock, not the pid, decides)
    (tmp_path / ".run.lock").write_text(f"{os.getppid()}\n")
    assert main(["run", "--out", str(out), "--overwrite", *RUN]) == 0
    assert not (tmp_path / ".run.lock").exists()


def test_a_lock_unlinked_while_waiting_is_not_shared(tmp_path):
    # the path no longer names the inode flocked: _acquire retries on the new file
    lock, out = tmp_path / ".x.lock", tmp_path / "x"
    first = sio._acquire(lock, out, [])
    lock.unlink()  # as a releasing holder does, between a rival's open and its flock
    second = sio._acquire(lock, out, [])
    try:
        assert sio._same_file(second, lock) and not sio._same_file(first, lock)
    finally:
        sio._release(lock, second)
        os.close(first)


def test_io_prints_nothing_and_returns_its_notes(tmp_path, capsys):
    out = tmp_path / "run"
    (tmp_path / ".run.lock").write_text(f"{_dead_pid()}\n")
    (tmp_path / f".run.new-{_dead_pid()}-0a1b2c3d").mkdir()
    notes: list[str] = []
    with sio.reserve(out, notes=notes):
        pass
    assert capsys.readouterr() == ("", "")
    assert any("stale lock" in n for n in notes) and any("half-written" in n for n in notes)
    assert list(tmp_path.iterdir()) == []


# --- interrupted runs -----------------------------------------------------------------------------

_SLOW_WRITER = """
import sys, time
from swarmguard.io import write_run
from swarmguard.scenario import build, load_scenario
from swarmguard.simulate import simulate
sc = load_scenario("single-swarm", {"simulation.duration": 1.0})
run = simulate(*build(sc), 20)
def slow(folder):
    (folder / "half.png").write_text("half")
    print("writing", flush=True)
    time.sleep(60)
write_run(sys.argv[1], run, sc, run.summary(), overwrite=True, figures=slow)
"""


def _wait_for(pred, timeout=60.0):
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout, "timed out"
        time.sleep(0.05)


def test_sigkill_while_writing_leaves_the_old_run_and_the_next_run_cleans(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), *RUN]) == 0
    stamp = (out / MARKER).read_text()
    files = _user_files(tmp_path / "mine")
    p = subprocess.Popen(
        [sys.executable, "-c", _SLOW_WRITER, str(out)], stdout=subprocess.PIPE, text=True
    )
    assert p.stdout.readline().strip() == "writing"
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    p.stdout.close()
    left = sorted(q.name for q in tmp_path.iterdir())
    assert f".run.new-{p.pid}" in " ".join(left) and ".run.lock" in left
    assert (out / MARKER).read_text() == stamp and not (out / "half.png").exists()
    # the next run takes over the lock, removes the half-written folder and says so
    assert main(["run", "--out", str(out), "--overwrite", *RUN]) == 0
    err = capsys.readouterr().err
    assert "stale lock" in err and "half-written" in err
    assert sorted(q.name for q in tmp_path.iterdir()) == ["mine", "run"]
    _survive(tmp_path / "mine", files)


def _default_sigint():
    """In the child before exec: SIGINT at its default and not blocked (both are inherited)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_mid_run_writes_nothing_and_keeps_the_old_run(tmp_path, sig):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), *RUN]) == 0
    stamp = (out / MARKER).read_text()
    # the child starts with SIGINT at its default: a test run in the background of a
    # non-interactive shell inherits SIGINT ignored, and Python keeps an inherited ignore
    p = subprocess.Popen(
        [sys.executable, "-m", "swarmguard", "run", "--out", str(out), "--overwrite",
         "--duration", "100000", "--quiet", "--no-figures"],
        stderr=subprocess.PIPE, text=True,
        preexec_fn=_default_sigint,
    )  # fmt: skip
    _wait_for(lambda: (tmp_path / ".run.lock").exists())
    time.sleep(0.5)  # well into the simulation
    p.send_signal(sig)
    try:
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 130 and "interrupted; nothing was written" in err
    assert "Traceback" not in err
    assert sorted(q.name for q in tmp_path.iterdir()) == ["run"]
    assert (out / MARKER).read_text() == stamp


def test_an_interrupt_inside_llvmlite_is_delivered_again_once_out():
    # the CI flake of test_sigint_mid_run...: the signal came while Numba compiled, inside one of
    # llvmlite's ctypes callbacks, which swallowed the KeyboardInterrupt; the run went on
    from swarmguard import cli

    with cli._terminate_as_interrupt():
        with pytest.raises(KeyboardInterrupt):  # anywhere else: at once
            cli._interrupt(signal.SIGTERM, sys._getframe())
        ns: dict = {}
        exec(
            compile("import sys\nframe = sys._getframe()", "/x/llvmlite/binding/fake.py", "exec"),
            ns,
        )
        cli._interrupt(signal.SIGTERM, ns["frame"])  # inside llvmlite: no raise there
        with pytest.raises(KeyboardInterrupt):  # but again a moment later
            time.sleep(10.0)


def test_a_crash_between_the_renames_is_repaired(tmp_path, capsys):
    # what a kill between "rename old aside" and "rename new in" leaves: no NAME, both hidden
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), *RUN]) == 0
    stamp = (out / MARKER).read_text()
    dead = _dead_pid()
    out.rename(tmp_path / f".run.old-{dead}-0a1b2c3d")
    (tmp_path / f".run.new-{dead}-0a1b2c3d").mkdir()
    files = _user_files(tmp_path / "mine")
    # a run that does not even overwrite finds the old run restored, and refuses to replace it
    assert main(["run", "--out", str(out), *RUN]) == 2
    err = capsys.readouterr().err
    assert "restored" in err and "half-written" in err and "--overwrite" in err
    assert (out / MARKER).read_text() == stamp
    assert sorted(q.name for q in tmp_path.iterdir()) == ["mine", "run"]
    _survive(tmp_path / "mine", files)


def test_leftovers_of_a_live_process_are_reported_not_touched(tmp_path, capsys):
    out = tmp_path / "run"
    busy = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        theirs = tmp_path / f".run.new-{busy.pid}-deadbeef"
        theirs.mkdir()
        assert main(["run", "--out", str(out), *RUN]) == 0
        assert "still running" in capsys.readouterr().err
        assert theirs.is_dir()
    finally:
        busy.kill()
        busy.wait()


# --- JSON -----------------------------------------------------------------------------------------


def _strict(text: str):
    def refuse(name):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_json_is_valid_for_nano_names_and_non_finite_values(tmp_path):
    rows = [
        {"name": "NaNo", "x": math.nan, "y": math.inf, "z": -math.inf, "n": np.int64(3)},
        {"name": "Infinity", "x": np.float32(1.5), "y": 2.0, "z": 0.0, "n": 2},
    ]
    extra = {"top": np.inf, "ok": np.bool_(1), "arr": np.array([1.0, np.nan])}
    out = sio.write_rows(tmp_path / "rows", "t", rows, extra=extra)
    data = _strict((out / "t.json").read_text())
    assert data["rows"][0] == {"name": "NaNo", "x": None, "y": None, "z": None, "n": 3}
    assert data["rows"][1] == {"name": "Infinity", "x": 1.5, "y": 2.0, "z": 0.0, "n": 2}
    assert data["top"] is None and data["ok"] is True and data["arr"] == [1.0, None]
    _strict((out / MARKER).read_text())
    with pytest.raises(TypeError):
        sio.dumps_json({"x": object()})


def test_metrics_json_of_a_swarm_named_nano(tmp_path):
    sc = tmp_path / "nano.toml"
    sc.write_text('name = "NaNo"\n[[swarms]]\nname = "NaNo"\ncount = 3\n')
    out = tmp_path / "r"
    assert main(["run", str(sc), "--out", str(out), *RUN]) == 0
    data = _strict((out / "metrics.json").read_text())
    assert data["scenario"] == "NaNo"
    assert 'name = "NaNo"' in (out / "scenario.toml").read_text()


def test_a_run_folder_of_an_older_swarmguard_may_be_overwritten(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), *RUN]) == 0
    (out / MARKER).unlink()  # as written before the marker existed
    assert main(["run", "--out", str(out), "--overwrite", *RUN]) == 0
    assert (out / MARKER).is_file()
    (out / MARKER).unlink()
    (out / "notes.txt").write_text("mine")  # no longer only what swarmguard writes
    assert main(["run", "--out", str(out), "--overwrite", *RUN]) == 2
    assert "not a swarmguard run folder" in _one_line_error(capsys)
    assert (out / "notes.txt").read_text() == "mine"
    # with the figures and the CSV of an older run, too
    (out / "notes.txt").unlink()
    for name in ("trajectories.csv", "trajectories.png", "min_distance.png", "swarm_scale.png"):
        (out / name).write_text("old")
    assert main(["run", "--out", str(out), "--overwrite", *RUN]) == 0
    assert (out / MARKER).is_file() and not (out / "min_distance.png").exists()


def _plan(folder: Path) -> dict[str, str]:
    folder.mkdir()
    files = {"plan.md": "a\n", "plan.csv": "1\n", "plan.json": "{}\n"}
    for name, text in files.items():
        (folder / name).write_text(text)
    return files


def test_a_users_folder_that_looks_like_a_table_or_a_run_is_not_overwritten(tmp_path, capsys):
    # STEM.csv/.md/.json is what an experiment writes, but without the marker it is the user's
    notes = tmp_path / "notes"
    files = _plan(notes)
    assert main(["run", "single-swarm", "--out", str(notes), "--overwrite", *RUN]) == 2
    line = _one_line_error(capsys)
    assert "not a swarmguard run folder" in line and "delete it yourself if it is yours" in line
    _survive(notes, files)
    assert sorted(p.name for p in notes.iterdir()) == sorted(files)
    with pytest.raises(OutputError, match="delete it yourself"):
        sio.write_rows(notes, "plan", [{"a": 1}], overwrite=True)
    _survive(notes, files)
    # metrics.json + scenario.toml + any PNG is not an older run folder either
    holiday = tmp_path / "holiday"
    holiday.mkdir()
    mine = {"holiday.png": "beach", "metrics.json": "{}", "scenario.toml": "x = 1"}
    for name, text in mine.items():
        (holiday / name).write_text(text)
    assert main(["run", "single-swarm", "--out", str(holiday), "--overwrite", *RUN]) == 2
    assert "delete it yourself if it is yours" in _one_line_error(capsys)
    _survive(holiday, mine)
    assert sorted(p.name for p in holiday.iterdir()) == sorted(mine)


def test_an_experiment_folder_without_the_marker_is_never_overwritten(tmp_path, capsys):
    rows = sio.write_rows(tmp_path / "rows", "t", [{"a": 1}])
    (rows / MARKER).unlink()  # as an older swarmguard wrote it, or as a user made it
    with pytest.raises(OutputError, match="delete it yourself if it is yours"):
        sio.write_rows(rows, "t", [{"a": 2}], overwrite=True)
    assert "| 1 |" in (rows / "t.md").read_text()


def test_out_errors_of_the_file_system_and_empty_or_root_paths_are_one_line(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "single-swarm", "--out", "a" * 300, *RUN]) == 2
    assert os.strerror(errno.ENAMETOOLONG) in _one_line_error(capsys)
    assert main(["run", "single-swarm", "--out", "", *RUN]) == 2
    assert _one_line_error(capsys) == "swarmguard: error: --out '': expected a folder path"
    assert main(["run", "single-swarm", "--out", "/", "--overwrite", *RUN]) == 2
    assert "--out /: is the filesystem root" in _one_line_error(capsys)
    assert list(tmp_path.iterdir()) == []
