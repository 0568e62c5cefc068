"""Value tables on disk, keyed by every parameter that shapes them.

A table is computed once per parameter set and reused. The file name is the SHA-256 of a canonical
JSON description of the dynamics, grid, radius, horizon and scheme, plus :data:`FORMAT`. The file holds
that description and a checksum of the values. A file that is unreadable, truncated, describes other
parameters, or fails its checksum is never used: it is recomputed and replaced. Writes go to a
temporary file in the same folder and are renamed into place, so a reader never sees half a table.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np

from .domain import Domain, conflict, victory_domain
from .dynamics import ControlAffineDynamics
from .grid import Grid
from .solver import PRESETS, SolverSettings

__all__ = [
    "FORMAT",
    "CacheWarning",
    "cached_conflict",
    "cached_domain",
    "default_cache_dir",
    "describe",
    "writable",
]

#: bump when the solver's output for the same parameters changes
FORMAT = 1


class CacheWarning(UserWarning):
    """The table cache could not be written; the tables were computed and used uncached."""


def default_cache_dir() -> Path:
    """``$SWARMGUARD_CACHE`` or ``~/.cache/swarmguard``."""
    return Path(os.environ.get("SWARMGUARD_CACHE", Path.home() / ".cache" / "swarmguard"))


def describe(grid, dynamics, radius, horizon, settings, grow) -> dict:
    """The canonical description a table is keyed by."""
    if isinstance(settings, str):
        settings = PRESETS[settings]
    if not dataclasses.is_dataclass(dynamics):
        raise TypeError(
            f"expected a dataclass dynamics (its fields key the cache), got {dynamics!r}"
        )
    return {
        "format": FORMAT,
        "dynamics": type(dynamics).__name__,
        "dynamics_params": {k: float(v) for k, v in dataclasses.asdict(dynamics).items()},
        "grid": {
            "lo": [float(v) for v in grid.lo],
            "hi": [float(v) for v in grid.hi],
            "shape": list(grid.shape),
            "periodic": list(grid.periodic),
        },
        "radius": float(radius),
        "horizon": float(horizon),
        "settings": dataclasses.asdict(settings),
        "grow_until_converged": bool(grow),
    }


def _checksum(values: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(values, dtype=np.float64).tobytes()).hexdigest()


def _read(path: Path, desc: dict, grid: Grid) -> tuple[np.ndarray, dict] | None:
    """The values and metadata stored at ``path`` if they are whole and describe ``desc``."""
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            values = np.array(data["values"])
    except Exception:  # unreadable, truncated or not ours: recompute
        return None
    if meta.get("description") != desc or values.shape != grid.shape:
        return None
    if meta.get("checksum") != _checksum(values):
        return None
    return values, meta


def _write(folder: Path, path: Path, values: np.ndarray, meta: dict) -> bool:
    """Store a table atomically; on a folder that cannot be written, warn and return False (the
    caller goes on with the table it computed, uncached)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}-", suffix=".npz", dir=folder)
    except OSError as exc:
        warnings.warn(
            f"cache folder {folder} cannot be written ({exc.strerror or exc}); "
            "going on without caching (set SWARMGUARD_CACHE to a writable folder)",
            CacheWarning,
            stacklevel=3,
        )
        return False
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(
                fh,
                values=values,
                meta=np.array(json.dumps({**meta, "checksum": _checksum(values)})),
            )
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        warnings.warn(
            f"cache file {path} could not be written ({exc.strerror or exc}); going on without it",
            CacheWarning,
            stacklevel=3,
        )
        return False
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return True


def writable(cache_dir: Path | None = None) -> bool:
    """Whether tables can be stored in ``cache_dir`` (default :func:`default_cache_dir`); warns
    once with a :class:`CacheWarning` when they cannot. Callers that load several tables ask
    once and pass ``store=False`` on, so a read-only cache gives one warning, not one per table."""
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".probe-", dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        warnings.warn(
            f"cache folder {folder} cannot be written ({exc.strerror or exc}); "
            "going on without caching (set SWARMGUARD_CACHE to a writable folder)",
            CacheWarning,
            stacklevel=2,
        )
        return False
    return True


def _path(kind: str, desc: dict, cache_dir: Path | None) -> tuple[Path, Path]:
    key = hashlib.sha256(json.dumps({"kind": kind, **desc}, sort_keys=True).encode()).hexdigest()
    if kind == "domain":  # the victory tables keep the key they had before C was cached too
        key = hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    return folder, folder / f"{kind}-{key[:32]}.npz"


def cached_domain(
    grid: Grid,
    dynamics: ControlAffineDynamics,
    radius: float,
    horizon: float,
    settings: SolverSettings | str = "high",
    grow_until_converged: bool = False,
    cache_dir: Path | None = None,
    progress=None,
    store: bool = True,
) -> tuple[Domain, bool]:
    """The victory domain from the cache, computed and stored if missing or bad.

    ``progress(tau, horizon)`` is called after every solver step when the table is computed.
    ``store=False`` computes a missing table without writing it (see :func:`writable`).

    Returns:
        ``(domain, hit)``: ``hit`` is True when the table came from disk.
    """
    desc = describe(grid, dynamics, radius, horizon, settings, grow_until_converged)
    folder, path = _path("domain", desc, cache_dir)
    found = _read(path, desc, grid) if path.exists() else None
    if found is not None:
        values, meta = found
        dom = Domain(
            grid, values, desc["radius"], meta["horizon"], meta["converged"], tuple(meta["volumes"])
        )
        return dom, True
    dom = victory_domain(
        grid,
        dynamics,
        radius,
        horizon,
        grow_until_converged=grow_until_converged,
        settings=settings,
        progress=progress,
    )
    meta = {
        "description": desc,
        "horizon": dom.horizon,
        "converged": dom.converged,
        "volumes": list(dom.volumes),
    }
    if store:
        _write(folder, path, dom.values, meta)
    return dom, False


def cached_conflict(
    grid: Grid,
    dynamics: ControlAffineDynamics,
    radius: float,
    horizon: float,
    settings: SolverSettings | str = "high",
    cache_dir: Path | None = None,
    progress=None,
    store: bool = True,
) -> tuple[np.ndarray, bool]:
    """The no-manoeuvre conflict table C (:func:`~.domain.conflict`) from the cache, computed and
    stored if missing or bad; keyed like :func:`cached_domain` and checked the same way.

    Returns:
        ``(values, hit)``: ``hit`` is True when the table came from disk.
    """
    desc = describe(grid, dynamics, radius, horizon, settings, False)
    folder, path = _path("conflict", desc, cache_dir)
    found = _read(path, desc, grid) if path.exists() else None
    if found is not None:
        return found[0], True
    values = conflict(grid, dynamics, radius, horizon, settings, progress=progress)
    if store:
        _write(folder, path, values, {"description": desc})
    return values, False
