"""Simulation 2's figures (seed Fig. 6): the stable scale against the cohesion weight, with bands."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ._style import SWARM_COLOURS, _save, plt

__all__ = ["save_scale_figures", "scale_figure"]

_TITLES = {
    "a": "Fig. 6(a): homing fixed, dispersion weight varied",
    "b": "Fig. 6(b): dispersion fixed, homing weight varied",
}


def scale_figure(rows: list[dict], family: str):
    """One family's curves (rows of ``experiments.scale.curve_rows``): the mean stable scale of
    the settled runs (solid; a hollow marker where fewer than half the runs settled) with its
    95 % band where at least 3 runs and half of them settled, and the mean over all runs, settled
    or not (dashed); below, the fraction of runs that settled and the mean heading weave."""
    fig, (ax, af, aw) = plt.subplots(
        3, 1, figsize=(6.4, 6.6), sharex=True, height_ratios=[3, 1, 1], constrained_layout=True
    )
    mine = [r for r in rows if r["family"] == family]
    values = sorted({r["value"] for r in mine})
    for k, v in enumerate(values):
        pts = sorted((r for r in mine if r["value"] == v), key=lambda r: r["cohesion"])
        c = np.array([r["cohesion"] for r in pts])
        m = np.array([r["scale_m"] for r in pts])
        half = np.array([r["settled"] >= max(1, r["runs"] / 2) for r in pts])
        banded = half & np.array([r["settled"] >= 3 for r in pts])
        lo = np.where(banded, [r["ci_low_m"] for r in pts], np.nan)
        hi = np.where(banded, [r["ci_high_m"] for r in pts], np.nan)
        col = SWARM_COLOURS[k % len(SWARM_COLOURS)]
        ax.plot(c, m, "-", color=col, label=f"{pts[0]['curve']} = {v:g}")
        ax.fill_between(c, lo, hi, color=col, alpha=0.2, lw=0)
        ax.plot(c[half], m[half], "o", color=col, ms=5)
        ax.plot(c[~half], m[~half], "o", mfc="none", mec=col, ms=6)
        ax.plot(c, [r["scale_all_m"] for r in pts], "--", color=col, lw=0.9, alpha=0.8)
        af.plot(c, [r["settled"] / max(r["runs"], 1) for r in pts], ".-", color=col)
        aw.plot(c, [r["weave_rad_s"] for r in pts], ".-", color=col)
    runs = max((r["runs"] for r in mine), default=0)
    ax.set_ylabel("stable scale [m]\n(mean member-centroid distance)")
    ax.set_title(_TITLES.get(family, family), fontsize=10)
    ax.plot([], [], "k--", lw=0.9, label="mean over all runs")
    ax.legend(fontsize=8, title=f"{runs} seeds per point; solid: settled runs, 95 % band",
              title_fontsize=7)  # fmt: skip
    ax.grid(alpha=0.3)
    af.set_ylabel("settled")
    af.set_ylim(-0.05, 1.05)
    af.grid(alpha=0.3)
    aw.set_xlabel("cohesion weight")
    aw.set_ylabel("weave [rad/s]")
    aw.grid(alpha=0.3)
    if not any(math.isfinite(r["scale_m"]) for r in mine):
        ax.text(0.5, 0.5, "no run settled", transform=ax.transAxes, ha="center")
    return fig


def save_scale_figures(folder: Path, rows: list[dict]) -> list[Path]:
    """``fig6a.png`` and ``fig6b.png`` into ``folder``."""
    figs = {f"fig6{f}.png": scale_figure(rows, f) for f in ("a", "b")}
    return _save(figs, folder, dpi=110)
