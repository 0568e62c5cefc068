"""Simulation 2 (seed §5.2, Fig. 6): the stable scale of a swarm against the rule weights.

Two families of curves, each the stable scale (:func:`swarmguard.metrics.stable_scale`) against
the cohesion weight:

- (a) homing fixed (:data:`HOMING_FIXED`), one curve per dispersion weight (:data:`DISPERSIONS`);
- (b) dispersion fixed (:data:`DISPERSION_FIXED`), one curve per homing weight (:data:`HOMINGS`).

The seed's values were lost with its formulas and figures; ours are the defaults of this
package's scenarios and a factor of two either side. The swarm is the ``single-swarm`` scenario
(12 UAVs from a 400 m scatter) homing on a point 200 km east, so that it flies in formation for
the whole run and never reaches its target. Each point is flown over several seeds; its value is
the mean over the seeds whose swarm settled, with a 95 % Student-t interval; runs that never
settled are counted, not averaged in. The heading weave over the same window is reported beside
it.

The cases run on the sweep engine (:mod:`swarmguard.sweep`): the results folder is a sweep store,
so an interrupted run, restarted with the same command, computes only the cases it lacks.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "COHESION",
    "DISPERSIONS",
    "DISPERSION_FIXED",
    "HOMINGS",
    "HOMING_FIXED",
    "best_rows",
    "curve_rows",
    "scale_study",
    "trend",
]

#: family (a): dispersion weights, homing fixed; family (b): homing weights, dispersion fixed
DISPERSIONS = (5.0, 10.0, 20.0)
HOMING_FIXED = 1.0
HOMINGS = (0.5, 1.0, 2.0)
DISPERSION_FIXED = 10.0
#: the cohesion weights of the default run
COHESION = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
#: a far target: the swarm flies in formation for the whole run [m]
FAR = [200_000.0, 0.0, 100.0]


def _label(family: str, value: float) -> str:
    key = "dispersion" if family == "a" else "homing"
    return f"{family}:{key}={value:g}"


def scale_study(
    cohesion=COHESION,
    seeds: int = 6,
    duration: float = 120.0,
    window: float = 40.0,
    tolerance: float = 0.1,
    dispersions=DISPERSIONS,
    homings=HOMINGS,
):
    """The study of both families (a :class:`swarmguard.sweep.Study`): a list of the family
    curves (label ``"a:dispersion=5"``...), crossed with the cohesion grid and the seeds."""
    from ..sweep import study_from_dict

    entries = [
        {"label": _label("a", d), "swarms[0].weights.dispersion": float(d),
         "swarms[0].weights.homing": HOMING_FIXED}
        for d in dispersions
    ] + [
        {"label": _label("b", h), "swarms[0].weights.dispersion": DISPERSION_FIXED,
         "swarms[0].weights.homing": float(h)}
        for h in homings
    ]  # fmt: skip
    raw = {
        "name": "scale",
        "scenario": "single-swarm",
        "seeds": int(seeds),
        "measure": "scale",
        "measure_options": {"window": float(window), "tolerance": float(tolerance)},
        "set": {"simulation.duration": float(duration), "swarms[0].waypoints": [FAR]},
        "grid": {"cohesion": {"key": "swarms[0].weights.cohesion",
                              "values": [float(c) for c in cohesion]}},
        "cases": entries,
    }  # fmt: skip
    return study_from_dict(raw, source="experiment scale")


def _t95(n: int) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, n - 1)) if n >= 2 else math.nan


def curve_rows(df) -> list[dict[str, Any]]:
    """One row per (curve, cohesion): runs, settled runs, the mean stable scale of the settled
    ones with its 95 % interval, the mean over all runs, and the mean heading weave."""
    rows = []
    for (label, coh), g in df.groupby(["label", "cohesion"], sort=False):
        family, rest = label.split(":", 1)
        key, value = rest.split("=")
        ok = g[g["status"] == "ok"]
        settled = ok[ok["settled"].astype(bool)]
        s = settled["stable_scale_m"].to_numpy(float)
        n = int(s.size)
        mean = float(s.mean()) if n else math.nan
        half = _t95(n) * float(s.std(ddof=1)) / math.sqrt(n) if n >= 2 else math.nan
        rows.append({
            "family": family, "curve": key, "value": float(value), "cohesion": float(coh),
            "runs": len(g), "failed": int(len(g) - len(ok)), "settled": n,
            "scale_m": mean, "ci_low_m": mean - half, "ci_high_m": mean + half,
            "scale_all_m": float(ok["stable_scale_m"].mean()) if len(ok) else math.nan,
            "weave_rad_s": float(ok["weave_rad_s"].mean()) if len(ok) else math.nan,
        })  # fmt: skip
    return rows


def best_rows(rows: list[dict]) -> list[dict[str, Any]]:
    """Per curve, the cohesion weight of the smallest stable scale, among the points where at
    least half the runs settled."""
    out = []
    curves = dict.fromkeys((r["family"], r["curve"], r["value"]) for r in rows)
    for fam, key, value in curves:
        pts = [r for r in rows if (r["family"], r["curve"], r["value"]) == (fam, key, value)]
        ok = [
            r for r in pts if r["settled"] >= max(1, r["runs"] / 2) and math.isfinite(r["scale_m"])
        ]
        if not ok:
            out.append({"family": fam, "curve": key, "value": value, "best_cohesion": math.nan,
                        "scale_m": math.nan, "ci_low_m": math.nan, "ci_high_m": math.nan,
                        "weave_rad_s": math.nan, "settled_points": 0})  # fmt: skip
            continue
        b = min(ok, key=lambda r: r["scale_m"])
        out.append({
            "family": fam, "curve": key, "value": value, "best_cohesion": b["cohesion"],
            "scale_m": b["scale_m"], "ci_low_m": b["ci_low_m"], "ci_high_m": b["ci_high_m"],
            "weave_rad_s": b["weave_rad_s"], "settled_points": len(ok),
        })  # fmt: skip
    return out


def trend(rows: list[dict]) -> dict[str, Any]:
    """The seed's two claims, checked on the curves.

    ``falls_then_rises``: per curve, whether the smallest settled mean lies strictly inside the
    cohesion range and is below both ends, where an end counts by its mean over *all* runs
    (unsettled too: a swarm that no longer settles is the seed's "stability decreases").
    ``homing_rises``: in family (b), the fraction of cohesion weights at which the settled mean
    scale grows with each step of the homing weight.
    """
    out: dict[str, Any] = {"falls_then_rises": {}, "homing_rises_fraction": math.nan}
    curves = dict.fromkeys((r["family"], r["curve"], r["value"]) for r in rows)
    for fam, key, value in curves:
        pts = sorted(
            (r for r in rows if (r["family"], r["curve"], r["value"]) == (fam, key, value)),
            key=lambda r: r["cohesion"],
        )
        means = np.array([r["scale_m"] for r in pts])
        if not np.isfinite(means).any():
            out["falls_then_rises"][f"{fam}:{key}={value:g}"] = False
            continue
        i = int(np.nanargmin(means))
        first, last = pts[0]["scale_all_m"], pts[-1]["scale_all_m"]
        inside = 0 < i < len(pts) - 1
        out["falls_then_rises"][f"{fam}:{key}={value:g}"] = bool(
            inside and means[i] < first and means[i] < last
        )
    fam_b = [r for r in rows if r["family"] == "b"]
    cohs = sorted({r["cohesion"] for r in fam_b})
    rising = []
    for c in cohs:
        vals = [r["scale_m"] for r in sorted(fam_b, key=lambda r: r["value"]) if r["cohesion"] == c]
        if len(vals) >= 2 and all(math.isfinite(v) for v in vals):
            rising.append(all(b > a for a, b in itertools.pairwise(vals)))
    if rising:
        out["homing_rises_fraction"] = float(np.mean(rising))
        out["homing_rises_points"] = f"{sum(rising)} of {len(rising)}"
    return out


def write_tables(folder: Path, rows: list[dict], best: list[dict], extra: dict) -> None:
    """``scale.csv/.md/.json`` (the curves) and ``best_cohesion.csv/.md`` into the store, each
    file written to a hidden name and renamed into place."""
    import os

    import pyarrow as pa
    import pyarrow.csv as pacsv

    from ..io import dumps_json, markdown_table

    def put(name: str, write) -> None:
        tmp = folder / f".{name}.{os.getpid()}.tmp"
        write(tmp)
        os.replace(tmp, folder / name)

    put("scale.csv", lambda p: pacsv.write_csv(pa.Table.from_pylist(rows), p))
    put("scale.md", lambda p: p.write_text(markdown_table(rows)))
    put("scale.json", lambda p: p.write_text(dumps_json({"rows": rows, "best": best, **extra})))
    put("best_cohesion.csv", lambda p: pacsv.write_csv(pa.Table.from_pylist(best), p))
    put("best_cohesion.md", lambda p: p.write_text(markdown_table(best)))
