"""A sweep's store: one Parquet file per finished case, written the moment it finishes.

The folder ``OUT`` of ``swarmguard sweep STUDY --out OUT`` holds:

- ``.swarmguard-run.json``: the marker (kind ``"sweep"``), as every folder swarmguard writes;
- ``study.toml``: the study file as last run; ``study.json``: its cases (id, key, params), axes
  and measure, what :func:`load_results` needs to put the rows in order;
- ``cases/``: a Parquet dataset, one file ``<key>.parquet`` per case that has a result: the case's
  params, ``seed``, ``case_id``, ``case_key``, ``status`` (``"ok"`` or ``"error"``), ``error``,
  ``wall_time_s``, ``worker`` (host:pid), ``numba_threads`` (the compiled kernels' threads),
  ``finished_at``, ``swarmguard_version``, ``git_revision``, and the
  measure's scalars. Each file is written to a hidden name and renamed into place, so a kill
  leaves whole files only (readers skip hidden names) and a case is never written twice.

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
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..io import MARKER, OutputError, dumps_json, reserve
from .engine import map_cases
from .study import Study

__all__ = [
    "KIND",
    "StudyChanged",
    "git_revision",
    "is_store",
    "load_dataset",
    "load_results",
    "run_study",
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


def _finished(out: Path) -> dict[str, dict]:
    """key -> {case_id, status} of every case file in the store."""
    found = {}
    folder = _cases_dir(out)
    if not folder.is_dir():
        return found
    for p in folder.glob("*.parquet"):
        if p.name.startswith("."):
            continue
        t = pq.read_table(p, columns=["case_id", "status"])
        found[p.stem] = {"case_id": t["case_id"][0].as_py(), "status": t["status"][0].as_py()}
    return found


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


def _plain(v: Any) -> Any:
    """A Parquet cell: None, bool, int, float or str (NumPy scalars as Python ones)."""
    if isinstance(v, np.generic):
        v = v.item()
    return v if v is None or isinstance(v, bool | int | float | str) else str(v)


def _write_case(out: Path, key: str, row: dict) -> None:
    # one row: Table.from_pylist and a plain (uncompressed, no statistics) file cost the client
    # about 1.9 ms a case, against about 4 ms with per-column arrays and the default writer
    table = pa.Table.from_pylist([{k: _plain(v) for k, v in row.items()}])
    folder = _cases_dir(out)
    tmp = folder / f".{key}.{os.getpid()}.tmp"
    pq.write_table(table, tmp, compression="none", write_statistics=False, use_dictionary=False)
    os.replace(tmp, folder / f"{key}.parquet")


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
) -> dict[str, int]:
    """Run ``study`` into the store ``out`` and return ``{"cases", "skipped", "computed",
    "failed"}`` (unique cases: two ids of one meaning are computed once).

    ``out`` may be new, empty, or a store of the same study (a restart: its finished cases are
    skipped); with ``overwrite``, any swarmguard folder is replaced. ``scheduler`` and
    ``workers``: see :func:`swarmguard.sweep.engine.map_cases`. ``progress(done, failed,
    total)`` after each case (``done`` counts skipped cases too). ``fn`` is the case function
    (default: :func:`swarmguard.sweep.measures.run_case`). The folder's lock is held throughout,
    so a second sweep into the same folder fails at once.
    """
    from .. import __version__
    from .measures import run_case

    fn = run_case if fn is None else fn
    out = Path(out)
    resume = out.is_dir() and is_store(out) and not overwrite
    with reserve(out, overwrite or resume, notes) as full:
        _start(full, fresh=overwrite and full.exists())
        finished = _finished(full)
        _check_same(out, study, finished)
        _write_study(full, study)
        unique: dict[str, Any] = {}
        first: dict[str, Any] = {}
        for c in study.cases:
            if c.key not in unique:
                unique[c.key], first[c.key] = c.payload, c
        ok = {k for k, v in finished.items() if v["status"] == "ok"}
        todo = [(k, p) for k, p in unique.items() if k not in ok]
        total, state = len(unique), {"done": len(unique) - len(todo), "failed": 0}
        version, revision = __version__, git_revision()
        if progress is not None:
            progress(state["done"], 0, total)

        def write(key: str, res: dict) -> None:
            case = first[key]
            row = {
                **case.params, "case_id": case.id, "case_key": key, "status": res["status"],
                "error": res["error"], "wall_time_s": res["wall_time_s"], "worker": res["worker"],
                "numba_threads": res.get("numba_threads", 0),
                "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "swarmguard_version": version, "git_revision": revision,
            }  # fmt: skip
            for k, v in res["metrics"].items():
                row[k if k not in row else f"metric.{k}"] = v
            _write_case(full, key, row)
            state["done"] += 1
            state["failed"] += res["status"] != "ok"
            if progress is not None:
                progress(state["done"], state["failed"], total)

        map_cases(fn, todo, write, scheduler, workers)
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
    rows = {}
    for p in _cases_dir(Path(out)).glob("*.parquet"):
        if not p.name.startswith("."):
            rows[p.stem] = pq.read_table(p).to_pylist()[0]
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
