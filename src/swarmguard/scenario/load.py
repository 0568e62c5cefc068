"""Loading a scenario: find it (built-in name or TOML path), parse, apply overrides, merge each
swarm's tables with the file's ``[defaults]``, validate it against :mod:`.schema`, and check the
relations between keys that no single field can check (distances in order, dt below the duration...).

Every mistake raises :class:`~.schema.ScenarioError` naming the key, the value and what was
expected, before anything runs.
"""

from __future__ import annotations

import copy
import itertools
import math
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from .schema import _SUBTABLES, Scenario, ScenarioError

__all__ = [
    "MAX_FILE_BYTES",
    "apply_override",
    "builtin_scenarios",
    "lattice_side",
    "load_scenario",
    "parse_scenario",
    "read_scenario",
    "validate_with",
]


def lattice_side(count: int, dim: int) -> int:
    """Points per side of the smallest square (cube) lattice holding ``count`` UAVs."""
    return max(1, math.ceil(count ** (1.0 / dim) - 1e-9))


def _key(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _expected(err: dict) -> str:
    kind, ctx = err["type"], err.get("ctx", {})
    if kind == "extra_forbidden":
        return "no such key (check the spelling)"
    if kind == "missing":
        return "a value (this key is required)"
    bounds = {
        "greater_than": ">",
        "greater_than_equal": ">=",
        "less_than": "<",
        "less_than_equal": "<=",
    }
    for name, op in bounds.items():
        if kind == name:
            return f"a number {op} {next(iter(ctx.values()))}"
    if kind == "finite_number":
        return "a finite number (not NaN or inf)"
    if kind == "too_short":
        return f"at least {ctx.get('min_length')} entries"
    return err["msg"][0].lower() + err["msg"][1:]


def _merge_defaults(raw: dict[str, Any], source: str) -> dict[str, Any]:
    """Fill each swarm's uav/distances/weights tables from the file's ``[defaults]`` table."""
    raw = copy.deepcopy(raw)
    defaults = raw.get("defaults", {})
    if not isinstance(defaults, dict):
        raise ScenarioError("defaults", defaults, "a table", source)
    for key in defaults:
        if key not in _SUBTABLES:
            raise ScenarioError(
                f"defaults.{key}", defaults[key], f"one of {sorted(_SUBTABLES)}", source
            )
    swarms = raw.get("swarms")
    if isinstance(swarms, list):
        for s in swarms:
            if not isinstance(s, dict):
                continue
            for key, table in defaults.items():
                if not isinstance(table, dict):
                    raise ScenarioError(f"defaults.{key}", table, "a table", source)
                own = s.get(key, {})
                if isinstance(own, dict):
                    s[key] = {**table, **own}
    return raw


def parse_scenario(raw: dict[str, Any], source: str = "") -> Scenario:
    """Validate a scenario given as a dict (as parsed from TOML; NumPy scalars are accepted)."""
    if not isinstance(raw, dict):
        raise ScenarioError(
            "scenario", type(raw).__name__, "a table (dict) of scenario keys", source
        )
    try:
        merged = _merge_defaults(_plain(raw), source)
    except RecursionError:
        raise ScenarioError("scenario", source, "tables nested less deeply") from None
    try:
        sc = Scenario.model_validate(merged)
    except ValidationError as exc:
        err = exc.errors()[0]
        raise ScenarioError(_key(err["loc"]), err.get("input"), _expected(err), source) from None
    _check_relations(sc, source)
    return sc


def _check_relations(sc: Scenario, source: str) -> None:
    sim = sc.simulation
    if sim.dt > sim.duration:
        raise ScenarioError("simulation.dt", sim.dt, f"dt <= duration ({sim.duration} s)", source)
    if sim.record_interval < sim.dt:
        raise ScenarioError(
            "simulation.record_interval", sim.record_interval, f">= dt ({sim.dt} s)", source
        )
    if sim.metrics_interval is not None and sim.metrics_interval < sim.dt:
        raise ScenarioError(
            "simulation.metrics_interval", sim.metrics_interval, f">= dt ({sim.dt} s)", source
        )
    if sc.controller != "rules":
        if not sim.planar:
            raise ScenarioError(
                "controller", sc.controller, "'rules' when simulation.planar = false "
                "(the MPC and peer controllers are planar)", source,
            )  # fmt: skip
        m = sc.mpc.step / sim.dt
        if sc.controller.startswith("mpc") and (abs(m - round(m)) > 1e-6 or round(m) < 1):
            raise ScenarioError(
                "mpc.step", sc.mpc.step, f"a whole multiple of simulation.dt ({sim.dt} s)", source
            )
        for i, s in enumerate(sc.swarms):
            if s.safety != "off":
                raise ScenarioError(
                    f"swarms[{i}].safety", s.safety, f"'off' with controller {sc.controller!r}",
                    source,
                )  # fmt: skip
    _check_safety_radius(sc, source)
    for i, s in enumerate(sc.swarms):
        d = s.distances
        chain = ["detection", "extended", "evasion", "min_interval", "collision_radius"]
        for hi, lo in itertools.pairwise(chain):
            if not getattr(d, lo) < getattr(d, hi):
                raise ScenarioError(
                    f"swarms[{i}].distances.{lo}",
                    getattr(d, lo),
                    f"{lo} < {hi} ({getattr(d, hi)} m)",
                    source,
                )
        if not d.min_interval <= d.expanded_interval < d.detection:
            raise ScenarioError(
                f"swarms[{i}].distances.expanded_interval",
                d.expanded_interval,
                f"min_interval ({d.min_interval} m) <= expanded_interval < detection "
                f"({d.detection} m)",
                source,
            )
        dim = 2 if sim.planar else 3
        side = lattice_side(s.count, dim)
        spacing = s.spread / side
        if s.count > 1 and 0.4 * spacing <= d.collision_radius:
            need = d.collision_radius / 0.4 * side
            raise ScenarioError(
                f"swarms[{i}].spread",
                s.spread,
                f"spread > {need:.1f} m so {s.count} UAVs can start outside the collision radius",
                source,
            )
        if sim.planar:
            for w, wp in enumerate(s.waypoints):
                if wp[2] != s.center[2]:
                    raise ScenarioError(
                        f"swarms[{i}].waypoints[{w}]",
                        list(wp),
                        f"altitude z = {s.center[2]} (the swarm's, since simulation.planar = true)",
                        source,
                    )
    for i, it in enumerate(sc.intruders):
        if not it.waypoints:
            continue
        if not it.turn_rate_deg_s > 0:
            raise ScenarioError(
                f"intruders[{i}].turn_rate_deg_s", it.turn_rate_deg_s,
                "a turn-rate bound > 0 [deg/s] for an intruder that follows waypoints", source,
            )  # fmt: skip
        if it.turn_end is not None or it.turn_start != 0:
            key = "turn_end" if it.turn_end is not None else "turn_start"
            raise ScenarioError(
                f"intruders[{i}].{key}", getattr(it, key),
                "no turn window for an intruder that follows waypoints", source,
            )  # fmt: skip
        for w, wp in enumerate(it.waypoints if sim.planar else ()):
            if wp[2] != it.start[2]:
                raise ScenarioError(
                    f"intruders[{i}].waypoints[{w}]", list(wp),
                    f"altitude z = {it.start[2]} (the intruder's, since simulation.planar = true)",
                    source,
                )  # fmt: skip
    from ..budget import check_scenario  # here: budget imports this package

    check_scenario(sc, source)  # derived sizes finite, state and tables within memory


def _check_safety_radius(sc: Scenario, source: str) -> None:
    """``simulation.safety_radius`` guards at least the collision volume (a smaller one would let
    pairs collide without ever being in conflict) and lies below every filtering swarm's minimum
    interval (the rules' own spacing: a larger protected volume would hold mates in conflict in
    normal flight)."""
    r = sc.simulation.safety_radius
    if r is None:
        return
    rc = max([s.distances.collision_radius for s in sc.swarms]
             + [i.collision_radius for i in sc.intruders])  # fmt: skip
    if r < rc:
        raise ScenarioError(
            "simulation.safety_radius", r,
            f">= the largest collision radius ({rc} m): the filter must guard the collision volume",
            source,
        )  # fmt: skip
    for i, s in enumerate(sc.swarms):
        if s.safety == "filter" and not r < s.distances.min_interval:
            raise ScenarioError(
                "simulation.safety_radius", r,
                f"< swarms[{i}].distances.min_interval ({s.distances.min_interval} m)", source,
            )  # fmt: skip


def builtin_scenarios() -> dict[str, str]:
    """Built-in scenario names -> one-line descriptions."""
    out = {}
    for f in sorted(resources.files("swarmguard.scenarios").iterdir(), key=lambda p: p.name):
        if f.name.endswith(".toml"):
            out[f.name[:-5]] = tomllib.loads(f.read_text()).get("description", "")
    return out


#: a scenario file larger than this is not a scenario (and would take long to parse) [bytes]
MAX_FILE_BYTES = 16 * 2**20
_INDEX = re.compile(r"^(?P<key>[^\[\]]+)\[(?P<index>\*|\d+)\]$")


def _decode(data: bytes, source: str) -> str:
    """The text of a scenario file, or a ScenarioError saying why it is not UTF-8 TOML text."""
    if b"\x00" in data:
        raise ScenarioError("scenario", source, "a TOML text file (found binary data: a NUL byte)")
    if data.startswith(b"\xef\xbb\xbf"):  # a UTF-8 byte-order mark: harmless, drop it
        data = data[3:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            "scenario", source,
            f"UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start} is not UTF-8)",
        ) from None  # fmt: skip


def _read(path: Path, source: str) -> str:
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ScenarioError(
                "scenario", source, f"a file of at most {MAX_FILE_BYTES} bytes, found {size}"
            )
        return _decode(path.read_bytes(), source)
    except OSError as exc:
        raise ScenarioError(
            "scenario", source, f"a readable file ({exc.strerror or exc})"
        ) from None


def _plain(value: Any) -> Any:
    """Override values as TOML would give them: NumPy scalars become Python ones (a seed given as
    ``np.int64(3)`` is a valid int), tuples become lists."""
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.ndarray):
        return _plain(value.item()) if value.ndim == 0 else [_plain(v) for v in value.tolist()]
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _brief(value: Any) -> Any:
    return f"an array of {len(value)}" if isinstance(value, list) else value


def apply_override(raw: dict[str, Any], key: str, value: Any) -> None:
    """Set one dotted override in a parsed scenario, in place.

    ``key`` is a dotted path of tables, e.g. ``simulation.seed``; a part may index an array of
    tables, ``swarms[1].mechanism``, or all of them, ``swarms[*].mechanism``. Missing tables are
    created; an index past the array's end, a part that is not a table, or an empty part raises
    :class:`ScenarioError` naming the override.
    """
    if not isinstance(key, str) or not key or any(not p for p in key.split(".")):
        raise ScenarioError("override", key, "a dotted key such as 'simulation.seed'")
    parts = key.split(".")
    nodes: list[dict] = [raw]
    where = ""
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        m = _INDEX.match(part)
        name = m["key"] if m else part
        where = f"{where}.{name}" if where else name
        nxt: list[dict] = []
        for node in nodes:
            if m is None:
                if last:
                    node[name] = value
                    continue
                child = node.setdefault(name, {})
                if not isinstance(child, dict):
                    raise ScenarioError(
                        f"override {key}",
                        _brief(child),
                        f"{where} to be a table, to set a key in it",
                    )
                nxt.append(child)
                continue
            seq = node.get(name)
            if not isinstance(seq, list):
                raise ScenarioError(f"override {key}", seq, f"{where} to be an array of tables")
            picks = range(len(seq)) if m["index"] == "*" else [int(m["index"])]
            for k in picks:
                if k >= len(seq):
                    raise ScenarioError(
                        f"override {key}", k, f"an index below {len(seq)} ({where} has {len(seq)})"
                    )
                if last:
                    seq[k] = value
                elif not isinstance(seq[k], dict):
                    raise ScenarioError(f"override {key}", seq[k], f"{where}[{k}] to be a table")
                else:
                    nxt.append(seq[k])
        nodes = nxt


def read_scenario(name_or_path: str | Path) -> tuple[dict[str, Any], str]:
    """The parsed TOML of a built-in scenario (by name) or of a file (by path), not validated yet,
    and its source (the name, or the path): what :func:`load_scenario` validates. A study reads
    its base scenario once with it and validates a copy per case, rather than reading the file
    (and every built-in's description) again for each case.

    Raises:
        ScenarioError: the file is missing, unreadable, not UTF-8 text, not TOML, or nested too
            deeply.
    """
    path = Path(name_or_path)
    name = str(name_or_path)
    builtins = resources.files("swarmguard.scenarios")
    known = builtin_scenarios()
    if path.is_file():
        source = str(path)
        text = _read(path, source)
    elif name in known:
        text, source = _decode(builtins.joinpath(f"{name}.toml").read_bytes(), name), name
    elif path.suffix == ".toml" or path.exists():
        raise ScenarioError("scenario", name, "an existing TOML file or a built-in name")
    else:
        raise ScenarioError("scenario", name, f"a TOML file or one of: {', '.join(known)}")
    try:
        return tomllib.loads(text), source
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("toml", source, f"valid TOML ({exc})") from None
    except RecursionError:
        raise ScenarioError(
            "toml", source, "TOML nested less deeply (the parser overflowed)"
        ) from None


def load_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Load a built-in scenario by name, or a TOML file by path, and validate it.

    Args:
        overrides: dotted keys to set before validation, e.g. ``{"simulation.seed": 3}`` or
            ``{"swarms[*].mechanism": "member"}`` (see :func:`apply_override`).

    Raises:
        ScenarioError: the file is missing, unreadable, not UTF-8 text, not TOML, nested too
            deeply, or a value is wrong; the message names the key, the value and what was expected.
    """
    raw, source = read_scenario(name_or_path)
    return validate_with(raw, source, overrides)


def validate_with(
    raw: dict[str, Any], source: str, overrides: dict[str, Any] | None = None
) -> Scenario:
    """Apply ``overrides`` (dotted keys, :func:`apply_override`) to ``raw`` in place and validate
    it (:func:`parse_scenario`); ``raw`` as :func:`read_scenario` gives it."""
    if overrides is not None and not isinstance(overrides, dict):
        raise ScenarioError(
            "overrides",
            type(overrides).__name__,
            "a dict of dotted keys, e.g. {'simulation.seed': 3}",
        )
    for key, value in (overrides or {}).items():
        apply_override(raw, key, _plain(value))
    return parse_scenario(raw, source)
