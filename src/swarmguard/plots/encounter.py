"""Figures of the encounter experiment (seed Figs 3–5): one row per encounter, one line or column
per evasion mechanism."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._style import _colour, _save, plt

__all__ = ["encounter_trajectories", "save_encounter_figures"]

_MECH_STYLE = {"none": ("0.5", ":"), "overall": ("tab:purple", "-"), "member": ("tab:green", "-")}


def _grid(results):
    names = list(dict.fromkeys(e.name for e in results))
    mechs = list(dict.fromkeys(e.mechanism for e in results))
    return names, mechs, {(e.name, e.mechanism): e for e in results}


def encounter_trajectories(results):
    """Seed Figs 3-4: ground tracks, one row per encounter and one column per mechanism."""
    names, mechs, at = _grid(results)
    fig, axes = plt.subplots(
        len(names), len(mechs), figsize=(4 * len(mechs), 3.6 * len(names)), dpi=100, squeeze=False
    )
    for r, name in enumerate(names):
        for c, mech in enumerate(mechs):
            ax = axes[r, c]
            e = at.get((name, mech))
            if e is None:
                ax.axis("off")
                continue
            run, n_sw = e.run, len(e.scenario.swarms)
            for g in range(run.n_swarms):
                sel = run.swarm == g
                colour = _colour(g) if g < n_sw else "k"
                ax.plot(run.frames_pos[:, sel, 0], run.frames_pos[:, sel, 1], color=colour, lw=0.6)
            hit = int(e.run.collisions.sum())
            ax.set_title(
                f"{name}, {mech}" + (f" ({hit} collision samples)" if hit else ""), fontsize=9
            )
            ax.set_aspect("equal", adjustable="datalim")
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
    fig.suptitle("Trajectories: swarm 1 blue, swarm 2 red, intruder black (x east, y north, m)")
    fig.tight_layout()
    return fig


def _per_encounter(results, ylabel, series, title, log=False):
    names, mechs, at = _grid(results)
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 2.6 * len(names)), dpi=100, squeeze=False)
    for r, name in enumerate(names):
        ax = axes[r, 0]
        for mech in mechs:
            e = at.get((name, mech))
            if e is None:
                continue
            colour, ls = _MECH_STYLE.get(mech, ("k", "-"))
            for label, y, style in series(e):
                ax.plot(e.run.t, y, color=colour, ls=style or ls, lw=1, label=f"{mech} {label}")
        if log:
            ax.set_yscale("log")
        ax.set_title(name, fontsize=9)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, ncol=3, loc="best")
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def save_encounter_figures(folder: Path, results) -> list[Path]:
    """Write the seed's Figs 3-5 for an encounter experiment into ``folder``."""

    def distances(e):
        n_sw = len(e.scenario.swarms)
        within = e.run.min_within[:, :n_sw].min(axis=1)
        rc = min(s.distances.collision_radius for s in e.scenario.swarms)
        return [("within", within, "--"), ("across", e.run.min_across, None)] + (
            [] if e.mechanism != "none" else [("collision radius", np.full_like(within, rc), ":")]
        )

    def scales(e):
        n_sw = len(e.scenario.swarms)
        return [(e.scenario.swarms[s].name, e.run.scale[:, s], None) for s in range(n_sw)]

    figs = {
        "fig3_4_trajectories.png": encounter_trajectories(results),
        "fig5a_min_distance.png": _per_encounter(
            results, "min distance [m]", distances,
            "Minimum distance between members (dashed: within a swarm, solid: across)", log=True,
        ),
        "fig5b_swarm_scale.png": _per_encounter(
            results, "max distance to centroid [m]", scales, "Swarm scale"
        ),
    }  # fmt: skip
    return _save(figs, folder)
