"""Sweeps: the largest real part (and verdict) as one parameter of a scenario's swarm varies."""

from __future__ import annotations

import math

import numpy as np

from ..scenario import Scenario, ScenarioError, parse_scenario
from .dynamics import ANALYSED_RULES, _size, case_from_scenario
from .numeric import stability

__all__ = ["SWEEP_KEYS", "parse_sweep", "sweep", "sweep_point"]


SWEEP_KEYS = (*ANALYSED_RULES, "k_psi", "k_gamma", "speed", "min_interval")


def parse_sweep(text: str) -> tuple[str, np.ndarray]:
    """``"cohesion=0:3:31"`` -> ("cohesion", 31 values from 0 to 3); raises ScenarioError."""
    expected = f"KEY=START:STOP:COUNT with KEY one of {', '.join(SWEEP_KEYS)} and COUNT >= 2"
    try:
        key, rng = text.split("=", 1)
        a, b, m = rng.split(":")
        a, b, m = float(a), float(b), int(m)
    except ValueError:
        raise ScenarioError("--sweep", text, expected) from None
    key = key.strip()
    if key not in SWEEP_KEYS or m < 2 or not (math.isfinite(a) and math.isfinite(b)):
        raise ScenarioError("--sweep", text, expected)
    if key in ANALYSED_RULES and min(a, b) < 0:
        raise ScenarioError("--sweep", text, "weights >= 0")
    if key not in ANALYSED_RULES and min(a, b) <= 0:
        raise ScenarioError("--sweep", text, f"{key} > 0")
    return key, np.linspace(a, b, m)


def with_value(sc: Scenario, swarm: int, key: str, value: float) -> Scenario:
    """``sc`` with swarm ``swarm``'s sweep key ``key`` (a rule weight or a ``SWEEP_KEYS`` entry)
    set to ``value``, validated again (a value the schema refuses raises ScenarioError)."""
    raw = sc.model_dump(exclude={"defaults"})
    s = raw["swarms"][swarm]
    if key in ANALYSED_RULES:
        s["weights"][key] = float(value)
    elif key == "min_interval":
        s["distances"]["min_interval"] = float(value)
    else:
        s["uav"][key] = float(value)
    return parse_scenario(raw, sc.name)


def sweep_point(payload: tuple) -> dict:
    """One point of :func:`sweep`: ``payload = (scenario, swarm, key, value, count)``; the row."""
    sc, swarm, key, val, count = payload
    c = case_from_scenario(with_value(sc, swarm, key, val), swarm, count)
    if all(c.weight(r) == 0 for r in ANALYSED_RULES):
        res = None
    else:
        res = stability(c)
    if res is None or res.verdict in ("no equilibrium",):
        row = {key: float(val), "max_real": math.nan, "decay_rate": math.nan}
        row["verdict"] = "no equilibrium"
        row["size_m"] = math.nan
        return row
    lead = -res.decay_rate
    smooth = res.verdict != "non-smooth"
    return {
        key: float(val),
        "max_real": lead if smooth else math.nan,
        "decay_rate": res.decay_rate if smooth else math.nan,
        "verdict": res.verdict,
        "size_m": _size(c, res.equilibrium.x),
    }


def sweep(
    sc: Scenario,
    key: str,
    values: np.ndarray,
    swarm: int = 0,
    count: int | None = None,
    progress=None,
    scheduler: str | None = "serial",
    workers: int | None = None,
) -> list[dict]:
    """The largest real part (and verdict) as one parameter of a scenario's swarm varies.

    Returns one row per value: ``{key, max_real, decay_rate, verdict, distance}``; ``max_real`` is
    NaN where there is no smooth equilibrium (the verdict says why). The points are cases of the
    sweep engine (:func:`swarmguard.sweep.map_values`): a plain loop by default, or a Dask cluster
    (``scheduler=None``: a local one of ``workers``; or an address).
    """
    from ..sweep import map_values

    payloads = [(sc, swarm, key, float(v), count) for v in values]
    return map_values(sweep_point, payloads, scheduler, workers, progress)
