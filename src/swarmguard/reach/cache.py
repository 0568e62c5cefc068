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
from pathlib import Path

import numpy as np

from .domain import Domain, victory_domain
from .dynamics import ControlAffineDynamics
from .grid import Grid
from .solver import PRESETS, SolverSettings

__all__ = ["FORMAT", "cached_domain", "default_cache_dir", "describe"]

#: bump when the solver's output for the same parameters changes
FORMAT = 1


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


def _load(path: Path, desc: dict, grid: Grid) -> Domain | None:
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
    return Domain(
        grid, values, desc["radius"], meta["horizon"], meta["converged"], tuple(meta["volumes"])
    )


def cached_domain(
    grid: Grid,
    dynamics: ControlAffineDynamics,
    radius: float,
    horizon: float,
    settings: SolverSettings | str = "high",
    grow_until_converged: bool = False,
    cache_dir: Path | None = None,
    progress=None,
) -> tuple[Domain, bool]:
    """The victory domain from the cache, computed and stored if missing or bad.

    ``progress(tau, horizon)`` is called after every solver step when the table is computed.

    Returns:
        ``(domain, hit)``: ``hit`` is True when the table came from disk.
    """
    desc = describe(grid, dynamics, radius, horizon, settings, grow_until_converged)
    key = hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()[:32]
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = folder / f"domain-{key}.npz"
    if path.exists():
        found = _load(path, desc, grid)
        if found is not None:
            return found, True
    dom = victory_domain(
        grid,
        dynamics,
        radius,
        horizon,
        grow_until_converged=grow_until_converged,
        settings=settings,
    )
    meta = {
        "description": desc,
        "checksum": _checksum(dom.values),
        "horizon": dom.horizon,
        "converged": dom.converged,
        "volumes": list(dom.volumes),
    }
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".domain-", suffix=".npz", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, values=dom.values, meta=np.array(json.dumps(meta)))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return dom, False
