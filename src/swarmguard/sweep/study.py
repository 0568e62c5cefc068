"""A study: a base scenario, a grid (and/or a list) of overrides, and seeds -> the cases to run.

A study file is TOML::

    name = "cohesion-scan"                  # optional; names the study in the store
    scenario = "single-swarm"               # a built-in name or a TOML path (relative to this file)
    seeds = 4                               # seeds 0..3 (simulation.seed), or a list [1, 5, 9]
    measure = "summary"                     # what each case reports: "summary" or "scale"

    [set]                                   # overrides applied to every case
    "simulation.duration" = 60.0

    [grid]                                  # every combination; the axes of the xarray Dataset
    cohesion = { key = "swarms[0].weights.cohesion", values = [0.0, 0.5, 1.0] }
    "swarms[*].weights.dispersion" = [5.0, 10.0]
    homing = { key = "swarms[0].weights.homing", range = [0.5, 2.0, 4] }   # start, stop, count

    [[cases]]                               # optional: override sets, crossed with the grid
    label = "slow"
    "swarms[0].uav.speed" = 15.0

    [measure_options]                       # keyword arguments of the measure (see measures.py)
    window = 40.0

Every override key is a dotted scenario key (:func:`swarmguard.scenario.load.apply_override`: per-swarm
keys such as ``swarms[1].weights.cohesion`` or ``swarms[*].mechanism`` too). Each case's scenario is
validated when the study is read, so a bad value is reported before anything runs, naming the axis.

A case's *key* is a hash of its meaning: the fully resolved scenario (every default filled in), the
measure and its options. Two cases that mean the same thing share a key (and are computed once);
an edit that changes what a case means changes its key, which is how a store detects a changed
study (:mod:`.store`).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..scenario import ScenarioError
from ..scenario.load import read_scenario, validate_with

__all__ = ["Case", "Study", "case_key", "load_study", "read_study", "study_from_dict"]

#: study keys at the top level of the file
_TOP = {"name", "scenario", "seeds", "measure", "set", "grid", "cases", "measure_options"}
#: the largest study accepted (cases); beyond, a store of one file per case gets unwieldy
MAX_CASES = 1_000_000


@dataclass(frozen=True)
class Case:
    """One case of a study.

    Attributes:
        id: readable, unique within the study: ``"cohesion=0.5,seed=3"`` (axes in study order).
        key: 16 hex digits, the hash of the case's meaning (:func:`case_key`).
        params: axis name -> value (grid axes, ``label`` for a list entry, ``seed``).
        payload: what the case function receives (plain, picklable data).
    """

    id: str
    key: str
    params: dict[str, Any]
    payload: Any = field(repr=False, compare=False)


@dataclass(frozen=True)
class Study:
    """A study's cases and axes. ``axes`` maps each axis to its values in order (the coordinates
    of :func:`swarmguard.sweep.load_dataset`); ``text`` is the file's text (kept in the store)."""

    name: str
    cases: tuple[Case, ...]
    axes: dict[str, list]
    measure: str = "summary"
    text: str = ""
    source: str = ""

    def __len__(self) -> int:
        return len(self.cases)


def case_key(meaning: Any) -> str:
    """16 hex digits of SHA-256 over the canonical JSON of ``meaning`` (sorted keys, no spaces;
    floats by repr, so 0.5 and 0.50 are the same case and 0.5 and 0.500001 are not)."""
    text = json.dumps(meaning, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _values(axis: str, spec: Any, source: str) -> tuple[str, list]:
    """(override key, values) of one grid entry: a list, or {key, values} / {key, range}."""
    key = axis
    if isinstance(spec, dict):
        unknown = set(spec) - {"key", "values", "range"}
        if unknown or "key" not in spec or ("values" in spec) == ("range" in spec):
            raise ScenarioError(
                f"grid.{axis}", spec, "a list, or a table {key, values} or {key, range}", source
            )
        key = spec["key"]
        if not isinstance(key, str) or not key:
            raise ScenarioError(f"grid.{axis}.key", key, "a dotted scenario key", source)
        if "range" in spec:
            rng = spec["range"]
            ok = isinstance(rng, list) and len(rng) == 3 and isinstance(rng[2], int)
            ok = ok and all(isinstance(v, int | float) and math.isfinite(v) for v in rng[:2])
            if not ok or rng[2] < 2:
                raise ScenarioError(
                    f"grid.{axis}.range", rng, "[start, stop, count] with count >= 2", source
                )
            a, b, m = float(rng[0]), float(rng[1]), rng[2]
            # rounded, so that a value reads as it will be written (0.1, not 0.1000000000000001)
            return key, [round(a + (b - a) * i / (m - 1), 12) for i in range(m)]
        spec = spec["values"]
    if not isinstance(spec, list) or not spec:
        raise ScenarioError(f"grid.{axis}", spec, "a non-empty list of values", source)
    if len({json.dumps(v, sort_keys=True) for v in spec}) < len(spec):
        raise ScenarioError(f"grid.{axis}", spec, "values without repeats", source)
    return key, list(spec)


def _seeds(spec: Any, source: str) -> list[int]:
    if isinstance(spec, bool):
        spec = None
    if isinstance(spec, int) and spec >= 1:
        return list(range(spec))
    if (
        isinstance(spec, list)
        and spec
        and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in spec)
        and len(set(spec)) == len(spec)
    ):
        return list(spec)
    raise ScenarioError("seeds", spec, "a count >= 1 or a list of distinct seeds >= 0", source)


def _label(v: Any) -> str:
    return repr(v) if isinstance(v, float) else str(v)


def study_from_dict(
    raw: dict[str, Any], base: Path | None = None, source: str = "study", text: str = ""
) -> Study:
    """Validate a parsed study (see the module doc) and build its cases; a mistake raises
    :class:`~swarmguard.scenario.ScenarioError` naming the study key, the value and what was
    expected. ``base`` is the folder relative scenario paths start from."""
    from .measures import MEASURES, check_options

    if not isinstance(raw, dict):
        raise ScenarioError("study", type(raw).__name__, "a TOML table", source)
    unknown = sorted(set(raw) - _TOP)
    if unknown:
        raise ScenarioError(unknown[0], raw[unknown[0]], f"one of {sorted(_TOP)}", source)
    if "scenario" not in raw or not isinstance(raw["scenario"], str) or not raw["scenario"]:
        raise ScenarioError("scenario", raw.get("scenario"), "a built-in name or a path", source)
    scenario = raw["scenario"]
    path = Path(scenario)
    if base is not None and not path.is_absolute() and (base / path).is_file():
        scenario = str(base / path)
    name = raw.get("name", Path(source).stem or "study")
    if not isinstance(name, str) or not name:
        raise ScenarioError("name", name, "a non-empty string", source)
    measure = raw.get("measure", "summary")
    if measure not in MEASURES:
        raise ScenarioError("measure", measure, f"one of {', '.join(MEASURES)}", source)
    options = raw.get("measure_options", {})
    if not isinstance(options, dict):
        raise ScenarioError("measure_options", options, "a table", source)
    check_options(measure, options, source)
    fixed = raw.get("set", {})
    if not isinstance(fixed, dict):
        raise ScenarioError("set", fixed, "a table of dotted scenario keys", source)
    grid = raw.get("grid", {})
    if not isinstance(grid, dict):
        raise ScenarioError("grid", grid, "a table: axis = list of values", source)
    listed = raw.get("cases", [])
    if not isinstance(listed, list) or not all(isinstance(c, dict) for c in listed):
        raise ScenarioError("cases", listed, "an array of tables ([[cases]])", source)
    seeds = _seeds(raw.get("seeds", 1), source)

    axes: dict[str, list] = {}
    keys: dict[str, str] = {}
    if listed:
        labels = [str(c.get("label", i)) for i, c in enumerate(listed)]
        if len(set(labels)) < len(labels):
            raise ScenarioError("cases", labels, "distinct labels", source)
        axes["label"] = labels
    for axis, spec in grid.items():
        if axis in ("label", "seed"):
            raise ScenarioError(f"grid.{axis}", spec, "an axis name other than label and seed")
        keys[axis], axes[axis] = _values(axis, spec, source)
    axes["seed"] = seeds
    count = math.prod(len(v) for v in axes.values())
    if count > MAX_CASES:
        raise ScenarioError("grid", f"{count} cases", f"at most {MAX_CASES} cases", source)

    # the base scenario read once; each case validates a copy of it with its overrides
    try:
        base_raw, base_source = read_scenario(scenario)
    except ScenarioError as exc:
        raise ScenarioError(exc.key, exc.value, exc.expected, source) from None
    entries = listed or [{}]
    grid_axes = list(grid)
    cases = []
    for e, entry in enumerate(entries):
        extra = {k: v for k, v in entry.items() if k != "label"}
        for combo in itertools.product(*(axes[a] for a in grid_axes)):
            for seed in seeds:
                params: dict[str, Any] = {}
                if listed:
                    params["label"] = axes["label"][e]
                over = {**fixed, **extra}
                for axis, value in zip(grid_axes, combo, strict=True):
                    params[axis] = value
                    over[keys[axis]] = value
                params["seed"] = seed
                over["simulation.seed"] = seed
                where = ",".join(f"{a}={_label(v)}" for a, v in params.items())
                try:
                    sc = validate_with(copy.deepcopy(base_raw), base_source, over)
                except ScenarioError as exc:
                    raise ScenarioError(
                        exc.key, exc.value, f"{exc.expected} (in case {where})", source
                    ) from None
                resolved = sc.model_dump(mode="json", exclude={"defaults"})
                payload = {"scenario": resolved, "measure": measure, "options": options}
                cases.append(Case(where, case_key(payload), params, payload))
    return Study(name, tuple(cases), axes, measure, text, source)


def read_study(path: str | Path) -> tuple[dict[str, Any], str]:
    """A study file's parsed TOML and its text, not validated yet (:func:`load_study` validates
    it); raises ScenarioError when the file is unreadable or not TOML."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        why = getattr(exc, "strerror", None) or str(exc)
        raise ScenarioError("study", source, f"a readable UTF-8 TOML file ({why})") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("toml", source, f"valid TOML ({exc})") from None


def load_study(path: str | Path) -> Study:
    """Read and validate a study file (see the module doc); raises ScenarioError."""
    raw, text = read_study(path)
    return study_from_dict(raw, Path(path).parent, str(path), text)
