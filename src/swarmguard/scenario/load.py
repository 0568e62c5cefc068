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
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from .schema import _SUBTABLES, Scenario, ScenarioError

__all__ = ["builtin_scenarios", "lattice_side", "load_scenario", "parse_scenario"]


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
    """Validate a scenario given as a dict (as parsed from TOML)."""
    merged = _merge_defaults(raw, source)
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
                "(the MPC controllers are planar)", source,
            )  # fmt: skip
        m = sc.mpc.step / sim.dt
        if abs(m - round(m)) > 1e-6 or round(m) < 1:
            raise ScenarioError(
                "mpc.step", sc.mpc.step, f"a whole multiple of simulation.dt ({sim.dt} s)", source
            )
        for i, s in enumerate(sc.swarms):
            if s.safety != "off":
                raise ScenarioError(
                    f"swarms[{i}].safety", s.safety, f"'off' with controller {sc.controller!r}",
                    source,
                )  # fmt: skip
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


def builtin_scenarios() -> dict[str, str]:
    """Built-in scenario names -> one-line descriptions."""
    out = {}
    for f in sorted(resources.files("swarmguard.scenarios").iterdir(), key=lambda p: p.name):
        if f.name.endswith(".toml"):
            out[f.name[:-5]] = tomllib.loads(f.read_text()).get("description", "")
    return out


def load_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Load a built-in scenario by name, or a TOML file by path, and validate it.

    Args:
        overrides: dotted keys to set before validation, e.g. ``{"simulation.seed": 3}``.
    """
    path = Path(name_or_path)
    name = str(name_or_path)
    builtins = resources.files("swarmguard.scenarios")
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ScenarioError("scenario", name, "an existing TOML file or a built-in name")
        text, source = path.read_text(), str(path)
    elif builtins.joinpath(f"{name}.toml").is_file():
        text, source = builtins.joinpath(f"{name}.toml").read_text(), name
    else:
        raise ScenarioError(
            "scenario", name, f"a TOML file or one of: {', '.join(builtin_scenarios())}"
        )
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("toml", source, f"valid TOML ({exc})") from None
    for key, value in (overrides or {}).items():
        node = raw
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return parse_scenario(raw, source)
