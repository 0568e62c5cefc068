"""A run folder as data: the trajectories as a pandas DataFrame (:func:`load_run`) or an xarray
Dataset with dimensions time x UAV (:func:`load_dataset`), and the metric series
(:func:`load_metrics`), each in one call.

The DataFrame is the long table of ``trajectories.parquet`` (one row per UAV per recorded frame:
t, frame, uav, swarm, swarm_name, x, y, z, psi, gamma, and safety for filtering runs); its
``attrs`` hold the run's summary (``metrics.json``) and the folder. The Dataset holds the same
values as ``[time, uav]`` arrays, the same layout as :meth:`swarmguard.Run.to_xarray`.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

__all__ = ["RunFolderError", "dataset_from_frames", "load_dataset", "load_metrics", "load_run"]

log = logging.getLogger(__name__)

#: per-frame values of a run, in the Dataset: name -> (long-table column, units)
VARIABLES = {
    "x": ("m", "east"),
    "y": ("m", "north"),
    "z": ("m", "up"),
    "psi": ("rad", "heading (track deflection angle)"),
    "gamma": ("rad", "path angle (track inclination angle)"),
    "safety": ("1", "decision-layer class: 0 free, 1 conflict, 2 emergency"),
}


class RunFolderError(ValueError):
    """The folder is not a readable swarmguard run folder (the message says what is missing)."""


def _folder(path) -> Path:
    folder = Path(path)
    if not folder.is_dir():
        raise RunFolderError(f"run folder {str(folder)!r}: expected an existing folder")
    if not any((folder / f).is_file() for f in ("trajectories.parquet", "trajectories.csv")):
        raise RunFolderError(
            f"run folder {str(folder)!r}: expected trajectories.parquet (written by `swarmguard run`)"
        )
    return folder


def load_run(path):
    """The trajectories of a run folder as a pandas DataFrame (long format, one row per UAV per
    frame); ``df.attrs`` has ``"summary"`` (metrics.json, or {}) and ``"folder"``."""
    import pandas as pd

    folder = _folder(path)
    parquet = folder / "trajectories.parquet"
    df = pd.read_parquet(parquet) if parquet.is_file() else pd.read_csv(folder / "trajectories.csv")
    summary = folder / "metrics.json"
    df.attrs["summary"] = json.loads(summary.read_text()) if summary.is_file() else {}
    df.attrs["folder"] = str(folder)
    log.debug("loaded %d trajectory rows from %s", len(df), folder)
    return df


def load_metrics(path):
    """The metric time series of a run folder (``metrics.parquet``) as a pandas DataFrame."""
    import pandas as pd

    folder = _folder(path)
    if not (folder / "metrics.parquet").is_file():
        raise RunFolderError(f"run folder {str(folder)!r}: expected metrics.parquet")
    return pd.read_parquet(folder / "metrics.parquet")


def dataset_from_frames(t, values: dict[str, np.ndarray], swarm, swarm_name=None, attrs=None):
    """An xarray Dataset with dimensions ``time`` ``[F]`` [s] x ``uav`` ``[N]`` from per-frame
    arrays ``[F, N]`` (names of :data:`VARIABLES`); ``swarm`` ``[N]`` (and ``swarm_name``) become
    coordinates along ``uav``."""
    import xarray as xr

    n = len(swarm)
    coords = {
        "time": np.asarray(t, float),
        "uav": np.arange(n),
        "swarm": ("uav", np.asarray(swarm)),
    }
    if swarm_name is not None:
        coords["swarm_name"] = ("uav", np.asarray(swarm_name, dtype=object).astype(str))
    data = {}
    for name, arr in values.items():
        units, what = VARIABLES[name]
        data[name] = (("time", "uav"), np.asarray(arr), {"units": units, "long_name": what})
    ds = xr.Dataset(data, coords=coords, attrs=dict(attrs or {}))
    ds["time"].attrs["units"] = "s"
    return ds


def load_dataset(path):
    """The trajectories of a run folder as an xarray Dataset (``time`` x ``uav``); the run's
    summary is in ``ds.attrs["summary"]`` (JSON text: netCDF attributes are flat)."""
    df = load_run(path)
    frames = int(df["frame"].max()) + 1 if len(df) else 0
    n = int(df["uav"].max()) + 1 if len(df) else 0
    if len(df) != frames * n:
        raise RunFolderError(
            f"run folder {df.attrs['folder']!r}: expected {frames} frames x {n} UAVs of "
            f"trajectory rows, got {len(df)}"
        )
    df = df.sort_values(["frame", "uav"], kind="stable")
    first = df[df["frame"] == 0]
    values = {
        name: df[name].to_numpy().reshape(frames, n) for name in VARIABLES if name in df.columns
    }
    t = df["t"].to_numpy().reshape(frames, n)[:, 0]
    names = first["swarm_name"].astype(str).to_numpy() if "swarm_name" in df.columns else None
    attrs = {"folder": df.attrs["folder"], "summary": json.dumps(df.attrs["summary"])}
    return dataset_from_frames(t, values, first["swarm"].to_numpy(), names, attrs)
