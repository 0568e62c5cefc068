"""What a study's case reports: fly its scenario, then reduce the run to named scalars.

- ``"summary"``: the run's summary (:meth:`swarmguard.run.Run.summary`), flattened: per-swarm lists
  become ``name_0``, ``name_1``..., nested tables ``table.name``; strings are dropped.
- ``"scale"``: the stable scale of each member swarm (:func:`swarmguard.metrics.stable_scale`): its
  value, whether the swarm settled and when, and the heading weave over the same window, with
  options ``window`` [s] and ``tolerance`` (relative).

:func:`run_case` is what the engine sends to a worker: plain data in (the resolved scenario as a
dict), plain scalars out.
"""

from __future__ import annotations

import inspect
import math
from typing import Any

from ..scenario import ScenarioError

__all__ = ["MEASURES", "check_options", "flatten", "run_case"]


def flatten(summary: dict, prefix: str = "") -> dict[str, float | int | bool | None]:
    """Scalars of a nested summary: lists indexed ``name_i``, tables ``table.name``; strings and
    other non-numbers dropped; None kept (a missing value, NaN in a table)."""
    out: dict[str, float | int | bool | None] = {}
    for k, v in summary.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, f"{name}."))
        elif isinstance(v, list | tuple):
            for i, x in enumerate(v):
                if x is None or isinstance(x, bool | int | float):
                    out[f"{name}_{i}"] = x
        elif v is None or isinstance(v, bool | int | float):
            out[name] = v
    return out


def _fly(scenario: dict):
    from ..conflicts import ConflictSettings
    from ..scenario import build, parse_scenario, schedule
    from ..simulate import simulate

    sc = parse_scenario(scenario, "case")
    state, params = build(sc)
    n_steps, record_every, metrics_every = schedule(sc)
    controller = None
    if sc.controller != "rules":
        from ..controllers import from_scenario

        controller = from_scenario(sc, state, params)
    run = simulate(
        state, params, n_steps, record_every, metrics_every, controller=controller,
        conflicts=ConflictSettings(**sc.conflicts.model_dump()),
    )  # fmt: skip
    return sc, run


def measure_summary(scenario: dict) -> dict:
    """The flattened :meth:`Run.summary` of the case's flight (``wall_time_s`` is the engine's)."""
    _, run = _fly(scenario)
    return flatten(run.summary())


def measure_scale(scenario: dict, window: float = 60.0, tolerance: float = 0.1) -> dict:
    """The stable scale of every member swarm over the last ``window`` seconds of the flight
    (:func:`swarmguard.metrics.stable_scale`), as ``stable_scale_m_<s>``, ``settled_<s>``,
    ``settle_time_s_<s>``, ``scale_spread_<s>`` and ``weave_rad_s_<s>`` (for one swarm without the
    ``_<s>``)."""
    from ..metrics import stable_scale

    _, run = _fly(scenario)
    out: dict[str, Any] = {}
    for s in range(int(run.n_member_swarms)):
        members = run.member & (run.swarm == s)
        r = stable_scale(
            run.frames_t, run.frames_pos[:, members], run.frames_psi[:, members], window, tolerance
        )
        one = run.n_member_swarms == 1
        out.update({k if one else f"{k}_{s}": v for k, v in r.row().items()})
    return out


#: measure name -> function(scenario dict, **options) -> dict of scalars
MEASURES = {"summary": measure_summary, "scale": measure_scale}


def check_options(measure: str, options: dict, source: str = "") -> None:
    """Refuse (ScenarioError) an option the measure does not take, or a non-number."""
    sig = inspect.signature(MEASURES[measure])
    allowed = [p for p in sig.parameters if p != "scenario"]
    for k, v in options.items():
        if k not in allowed:
            got = ", ".join(allowed) or "no options"
            raise ScenarioError(f"measure_options.{k}", v, f"one of: {got}", source)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
            raise ScenarioError(f"measure_options.{k}", v, "a finite number > 0", source)


def run_case(payload: dict) -> dict:
    """Fly one case of a study file and measure it (runs on a worker)."""
    return MEASURES[payload["measure"]](payload["scenario"], **payload["options"])
