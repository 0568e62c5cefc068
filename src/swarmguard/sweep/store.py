"""A sweep's store: each finished case written the moment it finishes, in a Parquet dataset.

The folder ``OUT`` of ``swarmguard sweep STUDY --out OUT`` holds:

- ``.swarmguard-run.json``: the marker (kind ``"sweep"``), as every folder swarmguard writes;
- ``study.toml``: the study file as last run; ``study.json``: its cases (id, key, params), axes
  and measure, what :func:`load_results` needs to put the rows in order;
- ``.probe``: this run's token; a worker that reads it there writes into the store itself;
- ``cases/``: a Parquet dataset, one file ``part-<batch>.parquet`` per batch of cases (the cases
  one Dask task ran; a store of an earlier version has one file ``<key>.parquet`` per case, read
  the same way). A row per case: its params, ``seed``, ``case_id``, ``case_key``, ``status``
  (``"ok"`` or ``"error"``), ``error``, ``wall_time_s``, ``worker`` (host:pid), ``numba_threads``
  (the compiled kernels' threads), ``finished_at``, ``swarmguard_version``, ``git_revision``, and
  the measure's scalars.

**The guarantee.** A case is in the store the moment it finishes: its row is appended, as one
``write`` of one whole JSON line, to its batch's journal ``cases/.journal-<batch>.jsonl``, by the
worker that ran it (or by this process, for workers that do not reach the folder). When the
batch's results reach this process, it writes the batch's rows to ``part-<batch>.parquet`` (to a
hidden name, then renamed) and removes the journal; the worker is on its next batch meanwhile. A
kill at any point leaves whole Parquet files and whole journal lines (a partial last line is not a
row), which readers count as stored; the next run folds what journals
remain into Parquet files before it starts. So a kill loses only the cases in flight, never a
finished one. Closing a batch costs 4-7 ms whatever its rows, a journal line about 0.05 ms
(``benchmarks/sweep.py``): the Parquet file is paid per batch, not per 17 ms case.

A case is stored once: a batch that Dask runs again after its worker died first reads back what
its earlier attempt stored and skips it. Should two rows of one case ever meet (a worker cut off
from its scheduler that still finishes), readers keep one: an ok row over a failed one, then the
later one.

A restart with the same study skips the cases that finished (``status`` ok) and computes the rest,
failed ones included. A study whose edit changed what a finished case means (its key differs
from the one stored under the same id), or that no longer holds a finished case, is refused
(:class:`StudyChanged`): results of two meanings are never mixed in one store.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import secrets
import shutil
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..io import MARKER, OutputError, dumps_json, reserve
from .engine import LocalStart, map_cases
from .study import Study

__all__ = [
    "KIND",
    "Sink",
    "StudyChanged",
    "case_row",
    "git_revision",
    "is_store",
    "load_dataset",
    "load_results",
    "run_study",
    "stored_rows",
]

#: the marker's kind of a sweep store
KIND = "sweep"
#: columns every row has (beside the params and the measure's scalars)
META = (
    "case_id", "case_key", "status", "error", "wall_time_s", "worker", "numba_threads", "finished_at",
    "swarmguard_version", "git_revision",
)  # fmt: skip


class StudyChanged(OutputError):
    """The study no longer matches the cases its store holds."""


@functools.cache
def git_revision() -> str:
    """The git revision of the package's source (``+dirty`` with local changes), or
    ``"unknown"`` outside a git checkout (an installed wheel)."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=10
        )
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", "."], cwd=here,
            capture_output=True, text=True, timeout=10,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def is_store(folder: str | Path) -> bool:
    """Whether ``folder`` is a sweep store (its marker says kind ``"sweep"``)."""
    try:
        info = json.loads((Path(folder) / MARKER).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(info, dict) and info.get("kind") == KIND


def _cases_dir(out: Path) -> Path:
    return out / "cases"


def _plain(v: Any) -> Any:
    """A Parquet cell: None, bool, int, float or str (NumPy scalars as Python ones)."""
    if isinstance(v, np.generic):
        v = v.item()
    return v if v is None or isinstance(v, bool | int | float | str) else str(v)


def _read_part(path: Path) -> list[dict]:
    try:
        return pq.read_table(path).to_pylist()
    except FileNotFoundError:  # folded away meanwhile (a retry's close)
        return []


def _read_journal(path: Path) -> list[dict]:
    """The rows of a journal: one JSON object per line; a last line without its newline (the
    writer was killed mid-write) is not a row yet."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return []
    rows = []
    for line in data.split(b"\n")[:-1]:
        try:
            rows.append(json.loads(line))
        except ValueError:  # pragma: no cover - each line is written whole, in one write()
            continue
    return rows


def stored_rows(out: str | Path) -> list[dict]:
    """Every row the store holds, as written (a case twice if two attempts wrote it): the rows of
    the journals of batches not closed yet (``.journal-*.jsonl``), then those of the Parquet files
    (``*.parquet``, one or many cases each). Hidden temporary files are skipped.

    Journals first: a batch closed while this reads has its rows in the journal read before or
    in the Parquet file listed after (perhaps both), never in neither."""
    folder = _cases_dir(Path(out))
    if not folder.is_dir():
        return []
    rows: list[dict] = []
    for p in sorted(folder.glob(".journal-*.jsonl")):
        rows += _read_journal(p)
    for p in sorted(folder.glob("*.parquet")):
        if not p.name.startswith("."):
            rows += _read_part(p)
    return rows


def _better(new: dict, old: dict) -> bool:
    """Of two rows of one case: an ok one over a failed one, then the later one."""
    rank_new, rank_old = new.get("status") == "ok", old.get("status") == "ok"
    if rank_new != rank_old:
        return rank_new
    return str(new.get("finished_at") or "") >= str(old.get("finished_at") or "")


def _rows(out: Path) -> dict[str, dict]:
    """case key -> its row (one per case: see :func:`_better`)."""
    best: dict[str, dict] = {}
    for row in stored_rows(out):
        key = row.get("case_key")
        if key is not None and (key not in best or _better(row, best[key])):
            best[key] = row
    return best


def _finished(out: Path) -> dict[str, dict]:
    """key -> {case_id, status} of every case the store holds."""
    return {k: {"case_id": r["case_id"], "status": r["status"]} for k, r in _rows(out).items()}


def _column(values: list) -> pa.Array:
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed kinds (a bool and a float): as text
        return pa.array([None if v is None else str(v) for v in values])


def _write_part(path: Path, rows: list[dict]) -> None:
    """Rows into one Parquet file, written to a hidden name and renamed into place."""
    names: dict[str, None] = {}
    for r in rows:
        names.update(dict.fromkeys(r))
    # the rows come from journals (JSON) and Parquet files: plain values already (``_plain`` on
    # every cell took 5 of the 10 ms a batch of 30 cost)
    table = pa.table({k: _column([r.get(k) for r in rows]) for k in names})
    tmp = path.parent / f".{path.name}.{os.getpid()}.tmp"
    # plain files (uncompressed, no statistics, no dictionaries): the cheapest pyarrow writes
    pq.write_table(table, tmp, compression="none", write_statistics=False, use_dictionary=False)
    os.replace(tmp, path)


@dataclass(frozen=True)
class Sink:
    """Where a study's cases go, as the engine hands them over (picklable: it travels to the
    workers, which write to the store themselves when they reach its folder).

    - :meth:`add`: a finished case is appended at once, as one line, to its batch's journal
      ``cases/.journal-<batch>.jsonl`` (one ``write`` of a whole line: a kill leaves whole lines
      and perhaps a partial last one, which readers ignore);
    - :meth:`close`: at the end of the batch its rows go into one Parquet file
      ``cases/part-<batch>.parquet`` (hidden name, then renamed) and the journal is removed;
    - :meth:`recover`: what an earlier attempt at the same batch stored (a task that Dask runs
      again after its worker died);
    - :meth:`reachable`: whether this process sees the store (the probe file with this run's
      token): a worker on another machine does not, and the client writes for it.
    """

    cases: str
    probe: str
    token: str

    def reachable(self) -> bool:
        if not self.token:  # a sink for this process alone (``worker_writes=False``)
            return False
        try:
            with open(self.probe) as f:
                return f.read() == self.token
        except OSError:
            return False

    def _journal(self, batch_id: str) -> str:
        return os.path.join(self.cases, f".journal-{batch_id}.jsonl")

    def _part(self, batch_id: str) -> Path:
        return Path(self.cases) / f"part-{batch_id}.parquet"

    def add(self, batch_id: str, key: str, payload: Any, res: dict) -> None:
        row = case_row(payload["row"], res)
        line = (json.dumps(row, allow_nan=True, default=_plain) + "\n").encode()
        fd = os.open(self._journal(batch_id), os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line)
        finally:
            os.close(fd)

    def recover(self, batch_id: str) -> dict[str, dict]:
        rows = _read_part(self._part(batch_id)) if self._part(batch_id).exists() else []
        rows += _read_journal(Path(self._journal(batch_id)))
        out = {}
        for r in rows:
            out[r["case_key"]] = {
                "status": r["status"], "error": r["error"], "value": None, "metrics": {},
                "wall_time_s": r["wall_time_s"], "worker": r["worker"],
                "numba_threads": r["numba_threads"], "first": True, "recovered": True,
            }  # fmt: skip
        return out

    def close(self, batch_id: str) -> None:
        journal = Path(self._journal(batch_id))
        if not journal.exists():
            return
        part = self._part(batch_id)
        rows = (_read_part(part) if part.exists() else []) + _read_journal(journal)
        unique = {}
        for r in rows:
            if r["case_key"] not in unique or _better(r, unique[r["case_key"]]):
                unique[r["case_key"]] = r
        if unique:
            _write_part(part, list(unique.values()))
        journal.unlink(missing_ok=True)


def case_row(base: dict, res: dict) -> dict:
    """A case's row: ``base`` (params, ``case_id``, ``case_key``, versions), then the run's
    columns (status, error, wall time, worker, threads, when), then the measure's scalars (a
    name already taken gets ``metric.`` in front)."""
    row = {
        **base, "status": res["status"], "error": res["error"],
        "wall_time_s": res["wall_time_s"], "worker": res["worker"],
        "numba_threads": res.get("numba_threads", 0),
        "finished_at": datetime.now().astimezone().isoformat(timespec="microseconds"),
    }  # fmt: skip
    for k, v in res["metrics"].items():
        row[k if k not in row else f"metric.{k}"] = _plain(v)
    return row


def _fold(out: Path) -> None:
    """Close the batches a killed run left open: their journals into Parquet files."""
    sink = Sink(str(_cases_dir(out)), "", "")
    for p in sorted(_cases_dir(out).glob(".journal-*.jsonl")):
        sink.close(p.name[len(".journal-") : -len(".jsonl")])


def _unwrap(fn: Callable[[Any], dict], item: dict) -> dict:
    return fn(item["payload"])


def _check_same(out: Path, study: Study, finished: dict[str, dict]) -> None:
    """Refuse a study that changed the meaning of a finished case (see the module doc)."""
    keys = {c.key for c in study.cases}
    by_id = {c.id: c.key for c in study.cases}
    for key, info in sorted(finished.items()):
        cid = info["case_id"]
        if key in keys:
            continue
        if cid in by_id:
            raise StudyChanged(
                f"--out {out}: the study changed: case {cid!r} now means something else (key "
                f"{by_id[cid]}, the store has {key}); use a new --out, or --overwrite to start again"
            )
        raise StudyChanged(
            f"--out {out}: the study changed: the store holds case {cid!r} (key {key}), which the "
            "study no longer has; use a new --out, or --overwrite to start again"
        )


def _write_study(out: Path, study: Study) -> None:
    info = {
        "name": study.name,
        "measure": study.measure,
        "source": study.source,
        "axes": study.axes,
        "cases": [{"id": c.id, "key": c.key, "params": c.params} for c in study.cases],
    }
    for name, text in (("study.json", dumps_json(info) + "\n"), ("study.toml", study.text)):
        tmp = out / f".{name}.{os.getpid()}.tmp"
        tmp.write_text(text)
        os.replace(tmp, out / name)


def _start(out: Path, fresh: bool) -> None:
    """Make ``out`` a store (called with its lock held): a new one, or (``fresh``) replace the
    marked folder that is there, renaming it aside before deleting it."""
    from ..io import _marker

    if fresh and out.exists():
        aside = out.parent / f".{out.name}.old-{os.getpid()}-{secrets.token_hex(4)}"
        os.rename(out, aside)
        shutil.rmtree(aside, ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    if not (out / MARKER).exists():
        (out / MARKER).write_text(_marker(KIND))
    _cases_dir(out).mkdir(exist_ok=True)


def run_study(
    study: Study,
    out: str | Path,
    scheduler: str | None = None,
    workers: int | None = None,
    overwrite: bool = False,
    progress: Callable[[int, int, int], None] | None = None,
    notes: list[str] | None = None,
    fn: Callable[[Any], dict] | None = None,
    batch: int | None = None,
    worker_writes: bool | None = None,
    cluster: Any = None,
) -> dict[str, int]:
    """Run ``study`` into the store ``out`` and return ``{"cases", "skipped", "computed",
    "failed"}`` (unique cases: two ids of one meaning are computed once).

    ``out`` may be new, empty, or a store of the same study (a restart: its finished cases are
    skipped); with ``overwrite``, any swarmguard folder is replaced. ``scheduler`` and
    ``workers``: see :func:`swarmguard.sweep.engine.map_cases`. ``progress(done, failed,
    total)`` as cases finish (``done`` counts skipped cases too; on a cluster, once per task).
    ``fn`` is the case function (default: :func:`swarmguard.sweep.measures.run_case`). ``batch``
    fixes the cases per Dask task (default: sized from their cost). ``worker_writes``: whether the
    workers write the cases to the store themselves (default: where they see its folder; False:
    one case per task, written here as it arrives). The folder's lock is held throughout, so a
    second sweep into the same folder fails at once.

    On a local cluster (``scheduler`` None) the cluster starts in the background while the store
    is set up (:class:`~swarmguard.sweep.engine.LocalStart`): at once for a new store (every case
    is to run), once the finished cases are known for a restart (none may be left). ``cluster``:
    a :class:`~swarmguard.sweep.engine.LocalStart` the caller began earlier (the CLI, before it
    validates the study), used instead; it is closed at the end either way.
    """
    from .measures import run_case

    fn = run_case if fn is None else fn
    out = Path(out)
    resume = out.is_dir() and is_store(out) and not overwrite
    if cluster is None and scheduler is None and not resume:
        cluster = LocalStart(workers)  # every case is to run: start it while the store opens
    try:
        return _run_study(study, out, scheduler, workers, overwrite, progress, notes, fn, batch,
                          worker_writes, cluster, resume)  # fmt: skip
    finally:
        if cluster is not None:
            cluster.close()  # a no-op when the engine closed it; here for an error on the way


def _run_study(
    study, out, scheduler, workers, overwrite, progress, notes, fn, batch, worker_writes, cluster,
    resume,
) -> dict[str, int]:  # fmt: skip
    from .. import __version__

    with reserve(out, overwrite or resume, notes) as full:
        _start(full, fresh=overwrite and full.exists())
        _fold(full)
        finished = _finished(full)
        _check_same(out, study, finished)
        _write_study(full, study)
        unique: dict[str, Any] = {}
        first: dict[str, Any] = {}
        for c in study.cases:
            if c.key not in unique:
                unique[c.key], first[c.key] = c.payload, c
        ok = {k for k, v in finished.items() if v["status"] == "ok"}
        version, revision = __version__, git_revision()
        todo = []
        for k, p in unique.items():
            if k not in ok:
                c = first[k]
                row = {**c.params, "case_id": c.id, "case_key": k}
                row.update(swarmguard_version=version, git_revision=revision)
                todo.append((k, {"payload": p, "row": row}))
        total, state = len(unique), {"done": len(unique) - len(todo), "failed": 0}
        if progress is not None:
            progress(state["done"], 0, total)

        def tick(key: str, res: dict) -> None:
            state["done"] += 1
            state["failed"] += res["status"] != "ok"
            if progress is not None:
                progress(state["done"], state["failed"], total)

        sink = None
        if todo:
            # the probe: a worker that reads this run's token there writes into the store itself
            token = "" if worker_writes is False else secrets.token_hex(8)
            probe = full / ".probe"
            probe.write_text(token)
            sink = Sink(str(_cases_dir(full)), str(probe), token)
        map_cases(
            functools.partial(_unwrap, fn), todo, tick, scheduler, workers, sink, batch, cluster
        )
    return {
        "cases": total, "skipped": total - len(todo), "computed": len(todo),
        "failed": state["failed"],
    }  # fmt: skip


def _study_info(out: Path) -> dict:
    try:
        return json.loads((Path(out) / "study.json").read_text())
    except (OSError, ValueError):
        raise OutputError(f"{out}: not a sweep store (no readable study.json)") from None


def load_results(out: str | Path) -> Any:
    """The store's results as a pandas DataFrame, one row per case of the study in study order
    (cases without a result yet have ``status`` NaN)."""
    import pandas as pd

    info = _study_info(out)
    rows = _rows(Path(out))
    records = []
    for c in info["cases"]:
        row = dict(rows.get(c["key"], {}))
        row.update(c["params"])
        row["case_id"], row["case_key"] = c["id"], c["key"]
        records.append(row)
    df = pd.DataFrame.from_records(records)
    if "status" not in df:
        df["status"] = None
    front = [*info["axes"], *META]
    return df[[k for k in front if k in df] + [k for k in df if k not in front]]


def load_dataset(out: str | Path) -> Any:
    """The store's results as an xarray Dataset over the study's axes (``label`` for a list of
    cases, the grid axes, ``seed``): one variable per numeric scalar of the measure (booleans as
    0/1 floats), NaN where a case failed or has not run, and ``status``."""
    info = _study_info(out)
    df = load_results(out)
    axes = list(info["axes"])
    skip = set(META) - {"status", "wall_time_s"}
    keep = ["status", "wall_time_s"]
    for k in df.columns:
        if k in axes or k in skip or k in keep:
            continue
        col = df[k]
        if (
            col.dtype == bool
            or col.dtype.kind in "fiub"
            or (
                col.dtype == object
                and all(isinstance(v, bool | int | float) or v is None for v in col)
            )
        ):
            keep.append(k)
    frame = df.set_index(axes)[keep].copy()
    for k in keep:
        if k != "status":
            with contextlib.suppress(TypeError, ValueError):
                frame[k] = frame[k].astype(float)
    ds = frame.to_xarray()
    ds.attrs["study"] = info["name"]
    ds.attrs["measure"] = info["measure"]
    return ds
