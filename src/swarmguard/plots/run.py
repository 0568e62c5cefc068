"""Figures of one run, drawn from its recorded data: ground tracks, separations, swarm scale,
altitude."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._style import _colour, _save, plt

__all__ = ["altitude", "min_distance", "save_run_figures", "swarm_scale", "trajectories"]

_MAX_TRACKS = 2000


def trajectories(run, names: list[str], waypoints: list[list] | None = None):
    """Ground tracks (x-y) coloured by swarm; start marked o, end marked >."""
    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    n = run.swarm.size
    show = np.arange(n) if n <= _MAX_TRACKS else np.linspace(0, n - 1, _MAX_TRACKS).astype(int)
    lw = 0.8 if show.size <= 100 else 0.3
    for s in range(run.n_swarms):
        sel = show[run.swarm[show] == s]
        if sel.size == 0:
            continue
        xy = run.frames_pos[:, sel, :2]
        ax.plot(xy[:, :, 0], xy[:, :, 1], color=_colour(s), lw=lw, alpha=0.8)
        ax.plot([], [], color=_colour(s), label=names[s])
        ax.scatter(xy[0, :, 0], xy[0, :, 1], s=8, color=_colour(s), marker="o")
        ax.scatter(xy[-1, :, 0], xy[-1, :, 1], s=10, color=_colour(s), marker=">")
    for route in waypoints or []:
        if route:
            r = np.asarray(route)
            ax.plot(r[:, 0], r[:, 1], "k*", ms=9, label=None)
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Trajectories (o start, > end, * waypoints)")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def min_distance(run, names: list[str], collision_radius: float, min_interval: float):
    """Minimum distance between members vs time, within each swarm and across swarms (seed Fig. 5a)."""
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for s in range(run.n_swarms):
        ax.plot(run.t, run.min_within[:, s], color=_colour(s), label=f"within {names[s]}")
    if run.n_swarms > 1:
        ax.plot(run.t, run.min_across, color="k", ls="--", label="across swarms")
    ax.axhline(collision_radius, color="crimson", lw=1, ls=":", label="collision radius")
    ax.axhline(min_interval, color="grey", lw=1, ls=":", label="minimum interval")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("minimum distance [m]")
    ax.set_yscale("log")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig


def swarm_scale(run, names: list[str]):
    """Largest member-to-centroid distance vs time per swarm (seed Fig. 5b)."""
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for s in range(run.n_swarms):
        ax.plot(run.t, run.scale[:, s], color=_colour(s), label=names[s])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("swarm scale (max distance to centroid) [m]")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def altitude(run, names: list[str]):
    """Altitude of every UAV vs time, coloured by swarm (3-D runs)."""
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for s in range(run.n_swarms):
        sel = np.flatnonzero(run.swarm == s)[:_MAX_TRACKS]
        ax.plot(run.frames_t, run.frames_pos[:, sel, 2], color=_colour(s), lw=0.7, alpha=0.8)
        ax.plot([], [], color=_colour(s), label=names[s])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("altitude z [m]")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def save_run_figures(folder: Path, run, scenario) -> list[Path]:
    """Write trajectories.png, min_distance.png, swarm_scale.png (and altitude.png for 3-D runs)."""
    names = scenario.group_names
    rc = min(s.distances.collision_radius for s in scenario.swarms)
    dmin = min(s.distances.min_interval for s in scenario.swarms)
    figs = {
        "trajectories.png": trajectories(run, names, [s.waypoints for s in scenario.swarms]),
        "min_distance.png": min_distance(run, names, rc, dmin),
        "swarm_scale.png": swarm_scale(run, names),
    }
    if not scenario.simulation.planar:
        figs["altitude.png"] = altitude(run, names)
    return _save(figs, folder)
