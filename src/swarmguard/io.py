"""Run folders: trajectories (Parquet, optional CSV), metrics, the resolved scenario, figures.

Nothing a user made is ever deleted, and a run folder is written whole or not at all:

- ``--out`` is refused when it is the current folder or one of its parents, the home folder or one
  of its parents, a filesystem root or mount point, a symlink, under ``/proc``, ``/sys`` or
  ``/dev``, a file, or not writable (:func:`check_out_dir`).
- Every folder swarmguard writes holds a marker file, :data:`MARKER` (``.swarmguard-run.json``:
  kind, version, time). ``overwrite`` replaces only a folder that holds the marker, is empty, or
  is exactly a run folder of an older swarmguard (before the marker): all of
  ``trajectories.parquet``, ``metrics.parquet``, ``metrics.json`` and ``scenario.toml``, optionally
  ``trajectories.csv`` and the run figures, and nothing else (:func:`_is_legacy`). An experiment's
  folder without the marker is never replaced.
- A folder ``NAME`` is written into a hidden sibling ``.NAME.new-PID-<random>``; the old ``NAME`` is
  renamed aside to ``.NAME.old-PID-<random>``, the new one renamed in, then the old one deleted. A crash
  at any moment leaves the old run or the new one.
- While a folder is written, its process holds ``fcntl.flock`` on ``.NAME.lock`` beside it (the
  file holds the pid, for the message): a second swarmguard aiming at the same folder fails
  clearly. The kernel releases the lock when its process dies, so a lock file left by a killed run
  is simply taken over.
- Hidden folders left by a killed run are cleaned when their pid is dead (and a lone ``.old``, the
  trace of a crash between the two renames, is restored to ``NAME``); others are reported.
- Nothing here prints: what the user should know (a folder cleaned or restored, a lock taken over)
  is appended to the ``notes`` list the caller passes to :func:`reserve` (the CLI prints it).
- JSON is written from clean values: NaN and ±inf become ``null``, NumPy values plain Python
  (:func:`json_clean`, :func:`dumps_json`).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import math
import os
import re
import secrets
import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

__all__ = [
    "MARKER",
    "OutputError",
    "atomic_file",
    "atomic_folder",
    "check_out_dir",
    "default_out",
    "dumps_json",
    "json_clean",
    "markdown_table",
    "reserve",
    "run_table",
    "series_table",
    "to_toml",
    "write_rows",
    "write_run",
]

#: the marker file in every folder swarmguard writes
MARKER = ".swarmguard-run.json"

_SYSTEM = ("/proc", "/sys", "/dev")
#: errors of the file system that are the user's to fix (read-only, permissions, full, too long)
_USER_ERRNOS = {
    errno.EROFS, errno.EACCES, errno.EPERM, errno.ENOSPC, errno.EDQUOT, errno.ENAMETOOLONG,
    errno.ENOTDIR, errno.ELOOP,
}  # fmt: skip
#: locks this process holds: lock path -> [open descriptor, nesting depth]
_HELD: dict[Path, list[int]] = {}


class OutputError(ValueError):
    """An output folder cannot (or must not) be written; the message says which and why."""


def default_out(name: str, root: Path = Path("results")) -> Path:
    """``root/name``, the default folder of a run of scenario ``name``; ``name`` must be one safe
    path component (not empty, ``.`` or ``..``, no ``/``, ``\\`` or NUL, not hidden)."""
    if (
        not name
        or name.strip() in (".", "..")
        or name != name.strip()
        or name.startswith(".")
        or any(c in name for c in "/\\\0")
        or len(name.encode()) > 200
    ):
        raise OutputError(
            f"scenario name {name!r} cannot name a folder (empty, '.', '..', hidden, or with / or "
            "\\); give the scenario another name or pass --out"
        )
    return Path(root) / name


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


#: the files every run folder of an older swarmguard (before the marker) held
_LEGACY_REQUIRED = frozenset(
    {"trajectories.parquet", "metrics.parquet", "metrics.json", "scenario.toml"}
)
#: the files such a folder may also have held (``--csv`` and the run figures)
_LEGACY_OPTIONAL = frozenset(
    {"trajectories.csv", "trajectories.png", "min_distance.png", "swarm_scale.png", "altitude.png"}
)


def _is_legacy(folder: Path) -> bool:
    """A run folder an older swarmguard wrote (before the marker): plain files only, all of
    :data:`_LEGACY_REQUIRED`, and nothing but those and :data:`_LEGACY_OPTIONAL`. Nothing else
    counts (an experiment's folder without the marker is never replaced)."""
    entries = list(folder.iterdir())
    if any(p.is_symlink() or not p.is_file() for p in entries):
        return False
    names = {p.name for p in entries}
    return _LEGACY_REQUIRED <= names <= _LEGACY_REQUIRED | _LEGACY_OPTIONAL


def _is_marked(folder: Path) -> bool:
    return (folder / MARKER).is_file() or _is_legacy(folder)


def _unwritable(folder: Path) -> str | None:
    """Why ``folder`` (the nearest existing ancestor of the target) cannot take new entries."""
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        return f"{folder} is not a folder"
    try:
        if os.statvfs(folder).f_flag & os.ST_RDONLY:
            return f"{folder} is on a read-only file system"
    except OSError:
        pass
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"{folder} is not writable"
    return None


def check_out_dir(out: str | Path, overwrite: bool) -> None:
    """Refuse (:class:`OutputError`, before any simulation) an ``out`` that must not or cannot be
    written; see the module's docstring for the rules. A path the file system rejects (too long, a
    loop, ...) is reported as ``--out OUT: <strerror>``."""
    if str(out).strip() == "":
        raise OutputError(f"--out {str(out)!r}: expected a folder path")
    try:
        _check_out_dir(Path(out), overwrite)
    except OSError as exc:
        raise OutputError(f"--out {out}: {exc.strerror or exc}") from None


def _check_out_dir(out: Path, overwrite: bool) -> None:
    if out.is_symlink():
        raise OutputError(f"--out {out}: is a symlink; refusing to write through it")
    absolute = Path(os.path.abspath(out))
    real = out.resolve()
    for system in _SYSTEM:
        if any(p == Path(system) or Path(system) in p.parents for p in (absolute, real)):
            raise OutputError(f"--out {out}: is under {system}; refusing to write there")
    if real.parent == real:
        raise OutputError(f"--out {out}: is the filesystem root; refusing to write there")
    cwd = Path.cwd().resolve()
    if real == cwd or real in cwd.parents:
        raise OutputError(
            f"--out {out}: is the current folder or one of its parents; refusing to write there"
        )
    home = Path.home().resolve()
    if real == home or real in home.parents:
        raise OutputError(f"--out {out}: is the home folder or one of its parents; refusing")
    if real.exists() and os.path.ismount(real):
        raise OutputError(f"--out {out}: is a mount point; refusing to write there")
    if real.exists() and not real.is_dir():
        raise OutputError(f"--out {out}: expected a folder, found a file")
    why = _unwritable(real.parent)
    if why is not None:
        raise OutputError(f"--out {out}: cannot write: {why}")
    if real.exists():
        try:
            entries = list(real.iterdir())
        except OSError as exc:
            raise OutputError(f"--out {out}: cannot read the folder ({exc.strerror})") from None
        if entries and not overwrite:
            raise OutputError(
                f"--out {out}: expected a new or empty folder, found one with files "
                "(pass --overwrite to replace a swarmguard run folder)"
            )
        if entries and not _is_marked(real):
            raise OutputError(
                f"--out {out}: not a swarmguard run folder; refusing to overwrite (no {MARKER}; "
                "delete it yourself if it is yours)"
            )
        if not os.access(real, os.W_OK | os.X_OK):
            raise OutputError(f"--out {out}: cannot write: {real} is not writable")


def _lock_path(out: Path) -> Path:
    return out.parent / f".{out.name}.lock"


def _read_pid(fd: int) -> str:
    try:
        return os.pread(fd, 64, 0).decode(errors="replace").strip()
    except OSError:
        return ""


def _same_file(fd: int, path: Path) -> bool:
    try:
        here, there = os.fstat(fd), os.stat(path)
    except FileNotFoundError:
        return False
    return (here.st_dev, here.st_ino) == (there.st_dev, there.st_ino)


def _acquire(lock: Path, out: Path, notes: list[str]) -> int:
    """Take ``fcntl.flock`` on ``lock`` (created if missing) and write our pid into it; return the
    open descriptor. A lock file nobody holds (left by a killed run) is taken over."""
    for _ in range(10):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_RDWR, 0o644)
        except OSError as exc:
            raise _user_error(exc, out) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _read_pid(fd)
            os.close(fd)
            who = f"pid {pid}" if pid.isdigit() else "a process that is starting"
            raise OutputError(
                f"--out {out}: another swarmguard (held by {who}) is writing this folder; wait "
                "for it to finish"
            ) from None
        except OSError as exc:
            os.close(fd)
            raise _user_error(exc, out) from None
        if not _same_file(fd, lock):  # released (unlinked) between our open and our flock
            os.close(fd)
            continue
        left = _read_pid(fd)
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        except OSError as exc:
            _release(lock, fd)
            raise _user_error(exc, out) from None
        if left:
            notes.append(f"taking over the stale lock {lock} (pid {left} is not running)")
        return fd
    raise OutputError(f"--out {out}: could not take the lock {lock}; try again")


def _release(lock: Path, fd: int) -> None:
    """Unlink the lock file (if it is still ours), then close it, which drops the flock."""
    try:
        if _same_file(fd, lock):
            with contextlib.suppress(FileNotFoundError):
                lock.unlink()
    finally:
        os.close(fd)


def _user_error(exc: OSError, out: Path) -> OSError | OutputError:
    if exc.errno in _USER_ERRNOS:
        return OutputError(f"--out {out}: cannot write: {exc.strerror} ({exc.filename or out})")
    return exc


_LEFTOVER = re.compile(r"^\.(?P<name>.+)\.(?P<kind>new|old)-(?P<pid>\d+)-[0-9a-f]+$")


def _leftovers(out: Path, notes: list[str]) -> None:
    """Clean (or report, in ``notes``) the hidden folders a killed run left beside ``out``; restore
    a lone ``.old`` to ``out`` (the trace of a crash between the two renames). Call with the lock
    held."""
    parent = out.parent
    if not parent.is_dir():
        return
    found = []
    for p in parent.iterdir():
        m = _LEFTOVER.match(p.name)
        if m and m["name"] == out.name and p.is_dir() and not p.is_symlink():
            found.append((p, m["kind"], int(m["pid"])))
    if not found:
        return
    dead = [(p, kind) for p, kind, pid in found if pid != os.getpid() and not _pid_alive(pid)]
    for p, _kind, pid in found:
        if pid != os.getpid() and _pid_alive(pid):
            notes.append(f"{p} was left by pid {pid}, which is still running; left as it is")
    olds = sorted((p for p, kind in dead if kind == "old"), key=lambda p: p.stat().st_mtime)
    if not out.exists() and olds:
        keep = olds.pop()
        os.rename(keep, out)
        notes.append(f"restored {out} from {keep.name}, left by an interrupted run")
    for p, kind in dead:
        if p.exists() and p != out:
            what = "half-written" if kind == "new" else "replaced"
            shutil.rmtree(p, ignore_errors=True)
            notes.append(f"removed {p.name}, a {what} folder left by an interrupted run")


@contextlib.contextmanager
def reserve(
    out: str | Path, overwrite: bool = False, notes: list[str] | None = None
) -> Iterator[Path]:
    """Check ``out`` and hold its lock for the block (a whole command: a second swarmguard aiming
    at the same folder fails at once instead of replacing this one's results).

    What the user should know (leftovers of a killed run cleaned, reported or restored, a lock
    file taken over) is appended to ``notes``; nothing is printed. Nested calls for the same
    folder in one process share the outer call's lock.
    """
    given = out
    check_out_dir(given, overwrite)
    out = Path(os.path.abspath(out))
    notes = [] if notes is None else notes
    lock = _lock_path(out)
    outer = lock not in _HELD
    if outer:
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise _user_error(exc, out) from None
        _HELD[lock] = [_acquire(lock, out, notes), 1]
    else:
        _HELD[lock][1] += 1
    try:
        if outer:
            _leftovers(out, notes)
            check_out_dir(given, overwrite)  # a restored folder is checked like any other
        yield out
    finally:
        held = _HELD[lock]
        held[1] -= 1
        if held[1] == 0:
            del _HELD[lock]
            _release(lock, held[0])


def _marker(kind: str) -> str:
    from . import __version__

    info = {
        "kind": kind,
        "version": __version__,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "pid": os.getpid(),
    }
    return dumps_json(info) + "\n"


@contextlib.contextmanager
def atomic_folder(
    out: str | Path, overwrite: bool = False, kind: str = "run", notes: list[str] | None = None
) -> Iterator[Path]:
    """Yield a hidden sibling folder to write into; on success it replaces ``out`` whole (rename
    aside, rename in, delete the old), on any error it is removed and ``out`` is left as it was.
    The folder gets the :data:`MARKER` file (``kind`` says what wrote it); ``notes`` as in
    :func:`reserve`."""
    shown = out
    with reserve(shown, overwrite, notes) as out:
        tag = f"{os.getpid()}-{secrets.token_hex(4)}"
        tmp = out.parent / f".{out.name}.new-{tag}"
        old = out.parent / f".{out.name}.old-{tag}"
        try:
            tmp.mkdir()
            (tmp / MARKER).write_text(_marker(kind))
        except OSError as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            raise _user_error(exc, shown) from None
        moved = False
        try:
            try:
                yield tmp
            except OSError as exc:
                raise _user_error(exc, shown) from None
            check_out_dir(shown, overwrite)  # nothing of the user's crept in meanwhile
            if out.exists():
                os.rename(out, old)
                moved = True
            os.rename(tmp, out)
            moved = False
        except BaseException:
            if moved and not out.exists():
                os.rename(old, out)
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def atomic_file(out: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a hidden sibling path to write one file into (an animation, a viewer); on success it
    replaces ``out`` (``os.replace``), on any error it is removed and ``out`` is left as it was.
    An existing ``out`` is replaced only with ``overwrite``; a folder, a symlink or a path under
    ``/proc``, ``/sys`` or ``/dev`` never."""
    out = Path(out)
    if not str(out) or str(out).endswith(os.sep):
        raise OutputError(f"output file {str(out)!r}: expected a file path")
    full = Path(os.path.abspath(out))
    if any(str(full) == d or str(full).startswith(d + os.sep) for d in _SYSTEM):
        raise OutputError(f"output file {str(out)!r} is under /proc, /sys or /dev")
    if out.is_symlink() or out.is_dir():
        raise OutputError(
            f"output file {str(out)!r} is a {'symlink' if out.is_symlink() else 'folder'}"
        )
    if out.exists() and not overwrite:
        raise OutputError(f"output file {str(out)!r} exists; pass --overwrite to replace it")
    try:
        full.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _user_error(exc, out) from None
    tmp = full.parent / f".{full.stem}.new-{os.getpid()}-{secrets.token_hex(4)}{full.suffix}"
    try:
        yield tmp
        os.replace(tmp, full)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise _user_error(exc, out) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def json_clean(obj: Any) -> Any:
    """``obj`` as plain JSON values: NaN and ±inf -> None, NumPy scalars and arrays -> Python,
    tuples -> lists, paths -> strings. Anything else raises TypeError."""
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.ndarray):
        return json_clean(obj.tolist())
    if isinstance(obj, dict):
        return {str(k): json_clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_clean(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def dumps_json(obj: Any, indent: int | None = 2) -> str:
    """Valid JSON text of ``obj`` (through :func:`json_clean`; never NaN or Infinity)."""
    return json.dumps(json_clean(obj), indent=indent, allow_nan=False)


def run_table(run, names: list[str]) -> pa.Table:
    """Trajectories as one row per UAV per recorded frame (long format)."""
    f, n = run.frames_pos.shape[:2]
    swarm = np.tile(run.swarm, f)
    cols = {
        "t": np.repeat(run.frames_t, n),
        "frame": np.repeat(np.arange(f, dtype=np.int64), n),
        "uav": np.tile(np.arange(n, dtype=np.int64), f),
        "swarm": swarm,
        "swarm_name": pa.array([names[s] for s in swarm]).dictionary_encode(),
        "x": run.frames_pos[:, :, 0].ravel(),
        "y": run.frames_pos[:, :, 1].ravel(),
        "z": run.frames_pos[:, :, 2].ravel(),
        "psi": run.frames_psi.ravel(),
        "gamma": run.frames_gamma.ravel(),
    }
    safety = np.asarray(getattr(run, "frames_safety", ()))
    if safety.shape == (f, n):  # the decision layer's class per UAV per frame (filtering runs)
        cols["safety"] = safety.ravel()
    return pa.table(cols)


def series_table(run) -> pa.Table:
    """Metric time series, one row per metric sample."""
    cols: dict[str, Any] = {"t": run.t, "min_across": run.min_across, "collisions": run.collisions}
    for s in range(run.n_swarms):
        cols[f"min_within_{s}"] = run.min_within[:, s]
        cols[f"scale_{s}"] = run.scale[:, s]
    # what the sensing and the decision layer could not see (issue 10: truncations are counted)
    for name in ("knn_truncated", "threats_truncated", "off_table"):
        series = np.asarray(getattr(run, name, ()))
        if series.shape == (len(run.t),):
            cols[name] = series
    return pa.table(cols)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return (
            repr(v)
            if math.isfinite(v)
            else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
        )
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(data: dict[str, Any]) -> str:
    """A small TOML writer for resolved scenarios (tables, arrays of tables, scalars, lists)."""
    lines: list[str] = []

    def table(d: dict, prefix: str, header: str | None) -> None:
        if header is not None:
            lines.append(header)
        subs = []
        for k, v in d.items():
            if v is None:
                continue
            if isinstance(v, dict):
                subs.append((k, v, False))
            elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                subs.append((k, v, True))
            else:
                lines.append(f"{k} = {_toml_value(v)}")
        for k, v, many in subs:
            name = f"{prefix}{k}"
            if many:
                for item in v:
                    lines.append("")
                    table(item, f"{name}.", f"[[{name}]]")
            elif v:
                lines.append("")
                table(v, f"{name}.", f"[{name}]")

    table(data, "", None)
    return "\n".join(lines) + "\n"


def write_run(
    out: Path,
    run,
    scenario,
    summary: dict[str, Any],
    csv: bool = False,
    overwrite: bool = False,
    figures: Callable[[Path], None] | None = None,
    notes: list[str] | None = None,
) -> Path:
    """Write one run folder atomically and return its path (``notes`` as in :func:`reserve`).

    Contents: ``trajectories.parquet`` (and ``trajectories.csv`` with ``csv``), ``metrics.parquet``
    (time series), ``metrics.json`` (summary), ``scenario.toml`` (as resolved, re-runnable), and the
    PNGs that ``figures(folder)`` writes.
    """
    with atomic_folder(out, overwrite, notes=notes) as tmp:
        traj = run_table(run, scenario.group_names)
        pq.write_table(traj, tmp / "trajectories.parquet")
        if csv:
            pacsv.write_csv(traj.drop(["swarm_name"]), tmp / "trajectories.csv")
        pq.write_table(series_table(run), tmp / "metrics.parquet")
        (tmp / "metrics.json").write_text(dumps_json(summary) + "\n")
        resolved = scenario.model_dump(exclude={"defaults"})
        (tmp / "scenario.toml").write_text(to_toml(resolved))
        if figures is not None:
            figures(tmp)
    return Path(out)


def markdown_table(rows: list[dict], digits: int = 2) -> str:
    """Rows of equal keys as a Markdown table (floats rounded, NaN shown as "-")."""
    keys = list(rows[0])

    def cell(v):
        if isinstance(v, float):
            return "-" if math.isnan(v) else f"{v:.{digits}f}"
        return str(v)

    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(cell(r[k]) for k in keys) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def write_rows(
    out: Path,
    stem: str,
    rows: list[dict],
    extra: dict[str, Any] | None = None,
    overwrite: bool = False,
    figures: Callable[[Path], None] | None = None,
    notes: list[str] | None = None,
) -> Path:
    """Write a results folder atomically: ``<stem>.csv``, ``<stem>.md``, ``<stem>.json`` and the
    PNGs that ``figures(folder)`` writes (``notes`` as in :func:`reserve`)."""
    with atomic_folder(out, overwrite, kind=stem, notes=notes) as tmp:
        pacsv.write_csv(pa.Table.from_pylist(rows), tmp / f"{stem}.csv")
        (tmp / f"{stem}.md").write_text(markdown_table(rows))
        payload = {"rows": rows, **(extra or {})}
        (tmp / f"{stem}.json").write_text(dumps_json(payload) + "\n")
        if figures is not None:
            figures(tmp)
    return Path(out)
