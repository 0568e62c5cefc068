"""Run folders: trajectories (Parquet, optional CSV), metrics, the resolved scenario, figures.

A run folder is written whole or not at all: everything goes to a hidden sibling folder first, which is
renamed into place at the end, so an interrupted or failed run never leaves a half-written output.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

__all__ = [
    "atomic_folder",
    "check_out_dir",
    "markdown_table",
    "run_table",
    "series_table",
    "to_toml",
    "write_rows",
    "write_run",
]


def check_out_dir(out: Path, overwrite: bool) -> None:
    """Fail early (before any simulation) if ``out`` cannot be written."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out}: expected a folder, found a file")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(
            f"--out {out}: expected a new or empty folder, found one with files (pass --overwrite)"
        )


@contextlib.contextmanager
def atomic_folder(out: Path, overwrite: bool = False) -> Iterator[Path]:
    """Yield a hidden sibling folder to write into; on success it replaces ``out`` whole, on any
    error it is removed and ``out`` is left as it was."""
    out = Path(out)
    check_out_dir(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        yield tmp
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def run_table(run, names: list[str]) -> pa.Table:
    """Trajectories as one row per UAV per recorded frame (long format)."""
    f, n = run.frames_pos.shape[:2]
    swarm = np.tile(run.swarm, f)
    return pa.table(
        {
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
    )


def series_table(run) -> pa.Table:
    """Metric time series, one row per metric sample."""
    cols: dict[str, Any] = {"t": run.t, "min_across": run.min_across, "collisions": run.collisions}
    for s in range(run.n_swarms):
        cols[f"min_within_{s}"] = run.min_within[:, s]
        cols[f"scale_{s}"] = run.scale[:, s]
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
) -> Path:
    """Write one run folder atomically and return its path.

    Contents: ``trajectories.parquet`` (and ``trajectories.csv`` with ``csv``), ``metrics.parquet``
    (time series), ``metrics.json`` (summary), ``scenario.toml`` (as resolved, re-runnable), and the
    PNGs that ``figures(folder)`` writes.
    """
    with atomic_folder(out, overwrite) as tmp:
        traj = run_table(run, scenario.group_names)
        pq.write_table(traj, tmp / "trajectories.parquet")
        if csv:
            pacsv.write_csv(traj.drop(["swarm_name"]), tmp / "trajectories.csv")
        pq.write_table(series_table(run), tmp / "metrics.parquet")
        (tmp / "metrics.json").write_text(json.dumps(summary, indent=2) + "\n")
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
) -> Path:
    """Write a results folder atomically: ``<stem>.csv``, ``<stem>.md``, ``<stem>.json`` and the
    PNGs that ``figures(folder)`` writes."""
    with atomic_folder(out, overwrite) as tmp:
        pacsv.write_csv(pa.Table.from_pylist(rows), tmp / f"{stem}.csv")
        (tmp / f"{stem}.md").write_text(markdown_table(rows))
        payload = {"rows": rows, **(extra or {})}
        text = json.dumps(payload, indent=2, default=float).replace("NaN", "null")
        (tmp / f"{stem}.json").write_text(text + "\n")
        if figures is not None:
            figures(tmp)
    return Path(out)
