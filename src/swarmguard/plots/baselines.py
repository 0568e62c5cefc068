"""The figures of the benchmark of methods (``experiments/baselines.py``): safety and efficiency
per encounter set, and the super-conflict against N (safety and decision time)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ._style import _save, plt

if TYPE_CHECKING:
    from ..experiments.baselines import Flight

__all__ = ["baselines_figures", "save_baselines_figures"]

_COLOURS = {
    "rules+hji/overall": "tab:blue",
    "rules+hji/member": "tab:green",
    "mpc": "tab:orange",
    "orca": "tab:red",
    "mvp": "tab:purple",
    "cbf": "tab:brown",
}


def _bars(ax, totals: list[dict], key: str, title: str, log: bool = False) -> None:
    sets = list(dict.fromkeys(t["set"] for t in totals))
    methods = list(dict.fromkeys(t["method"] for t in totals))
    width = 0.8 / max(len(methods), 1)
    for k, m in enumerate(methods):
        vals = []
        for s in sets:
            v = [t[key] for t in totals if t["set"] == s and t["method"] == m]
            vals.append(v[0] if v and np.isfinite(v[0]) else np.nan)
        x = np.arange(len(sets)) + (k - (len(methods) - 1) / 2) * width
        shown = np.asarray(vals, float)
        if log:
            shown = shown + 1.0  # counts on a log axis: 0 drawn at 1
        ax.bar(x, shown, width, color=_COLOURS.get(m, "k"), label=m)
    ax.set_xticks(np.arange(len(sets)), sets)
    if log:
        ax.set_yscale("log")
        ax.set_ylabel(f"{key} + 1")
    else:
        ax.set_ylabel(key)
    ax.set_title(title, fontsize=10)
    ax.grid(True, axis="y", alpha=0.3)


def baselines_figures(flights: Sequence[Flight], totals: list[dict]) -> dict:
    """``{name: figure}``: ``baselines_safety.png`` (collision pairs, NMAC and LoS events per set
    and method), ``baselines_efficiency.png`` (extra path and track cost), and, when the
    super-conflict was flown, ``baselines_super.png`` (collision pairs, NMAC, LoS and the median
    decision time against N)."""
    figs = {}
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    _bars(axes[0], totals, "collision_pairs", "collision pairs (sum over the set)", log=True)
    _bars(axes[1], totals, "nmac_events", "NMAC events", log=True)
    _bars(axes[2], totals, "los_events", "LoS events", log=True)
    axes[0].legend(fontsize=8)
    fig.suptitle("Safety: every method on the same encounters")
    fig.tight_layout()
    figs["baselines_safety.png"] = fig
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    _bars(axes[0], totals, "extra_path_pct", "extra path vs the planned route [%] (completed)")
    _bars(axes[1], totals, "track_cost_rad_s", "track cost [rad s / s] (completed)")
    _bars(axes[2], totals, "completed", "share of members that completed their route")
    axes[0].legend(fontsize=8)
    fig.suptitle("Efficiency: every method on the same encounters")
    fig.tight_layout()
    figs["baselines_efficiency.png"] = fig
    sup = [f for f in flights if f.set == "super"]
    if sup:
        fig, axes = plt.subplots(1, 4, figsize=(18, 4.5))
        for m in dict.fromkeys(f.method for f in sup):
            fs = sorted((f for f in sup if f.method == m), key=lambda f: f.n_uav)
            n = np.array([f.n_uav for f in fs])
            colour = _COLOURS.get(m, "k")
            rows = [f.row() for f in fs]
            for ax, key in zip(axes[:3], ("collision_pairs", "nmac_events", "los_events"),
                               strict=True):  # fmt: skip
                ax.plot(n, [r[key] + 1 for r in rows], marker="o", color=colour, label=m)
            axes[3].plot(n, [r["decision_median_ms"] for r in rows], marker="o", color=colour,
                         label=m)  # fmt: skip
        for ax, title in zip(
            axes, ("collision pairs + 1", "NMAC events + 1", "LoS events + 1",
                   "decision time per cycle [ms] (median)"), strict=True,
        ):  # fmt: skip
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("N (UAVs on the circle)")
            ax.set_title(title, fontsize=10)
            ax.grid(True, which="both", alpha=0.3)
        axes[3].legend(fontsize=8)
        fig.suptitle("The super-conflict: N UAVs on a circle, each flying to its antipode")
        fig.tight_layout()
        figs["baselines_super.png"] = fig
    return figs


def save_baselines_figures(folder: Path, flights: Sequence[Flight], totals: list[dict]):
    """Write :func:`baselines_figures` into ``folder``."""
    return _save(baselines_figures(flights, totals), folder, dpi=110)
