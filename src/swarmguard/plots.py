"""Figures of a run, drawn from recorded data only (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

__all__ = [
    "SWARM_COLOURS",
    "save_campaign_figures",
    "save_domain_figures",
    "save_encounter_figures",
    "save_run_figures",
]

#: swarm 1 blue, swarm 2 red, as in the seed's figures 3-4; then the default cycle
SWARM_COLOURS = ["tab:blue", "tab:red", "tab:green", "tab:orange", "tab:purple", "tab:brown"]
_MAX_TRACKS = 2000


def _colour(s: int) -> str:
    return SWARM_COLOURS[s % len(SWARM_COLOURS)]


_MECH_STYLE = {"none": ("0.5", ":"), "overall": ("tab:purple", "-"), "member": ("tab:green", "-")}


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


def _save(figs: dict, folder: Path) -> list[Path]:
    """Write each figure as ``folder/<name>`` and close it."""
    paths = []
    for name, fig in figs.items():
        path = Path(folder) / name
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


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


def domain_slices(grid, values: dict, headings_deg: list[float], radius: float):
    """Zero level sets of each value table in the (x_r, y_r) plane at chosen relative headings."""
    colours = {"unavoidable": "crimson", "conflict (UAV straight)": "darkorange",
               "conflict (both straight)": "tab:blue"}  # fmt: skip
    fig, axes = plt.subplots(
        1, len(headings_deg), figsize=(4.2 * len(headings_deg), 3.8), dpi=100, squeeze=False
    )
    xs, ys, ps = grid.axis(0), grid.axis(1), grid.axis(2)
    for ax, h in zip(axes[0], headings_deg, strict=True):
        k = int(np.argmin(np.abs(np.angle(np.exp(1j * (ps - np.radians(h)))))))
        for name, v in values.items():
            ax.contour(xs, ys, v[:, :, k].T, levels=[0.0], colors=colours.get(name, "k"))
            ax.plot([], [], color=colours.get(name, "k"), label=name)
        ax.add_patch(plt.Circle((0, 0), radius, color="k", alpha=0.15, label="collision region"))
        ax.plot([0], [0], "k>", ms=8)
        ax.set_aspect("equal")
        ax.set_title(f"relative heading {np.degrees(ps[k]):.0f}°", fontsize=9)
        ax.set_xlabel("x_r (along the UAV's track) [m]")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("y_r [m]")
    axes[0, -1].legend(fontsize=7, loc="lower right")
    fig.suptitle("Cognitive security domain: boundaries of the sets (inside = closer to the disc)")
    fig.tight_layout()
    return fig


def safe_interval_line(xs, lo, hi, empty, u_max: float, label: str):
    """Safe turn-rate interval [lo, hi] along a line of relative states."""
    fig, ax = plt.subplots(figsize=(7, 3.5), dpi=110)
    ok = ~empty
    ax.fill_between(xs, np.where(ok, lo, np.nan), np.where(ok, hi, np.nan), color="tab:green",
                    alpha=0.35, label="safe turn rates")  # fmt: skip
    ax.plot(xs, np.where(empty, 0.0, np.nan), "r.", ms=4, label="no safe control (unavoidable)")
    ax.axhline(u_max, color="grey", lw=0.8, ls=":")
    ax.axhline(-u_max, color="grey", lw=0.8, ls=":")
    ax.set_xlabel(label)
    ax.set_ylabel("UAV turn rate u [rad/s]")
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def save_domain_figures(folder: Path, grid, values: dict, headings_deg, radius, line) -> list[Path]:
    """Write ``domain_slices.png`` and ``safe_interval.png`` into ``folder``."""
    xs, lo, hi, empty, u_max, label = line
    return _save(
        {
            "domain_slices.png": domain_slices(grid, values, headings_deg, radius),
            "safe_interval.png": safe_interval_line(xs, lo, hi, empty, u_max, label),
        },
        folder,
    )


def campaign_closest(results):
    """Histogram of each encounter's closest approach, filter against off, one panel per pursuer."""
    pursuers = list(dict.fromkeys(r.pursuer for r in results))
    fig, axes = plt.subplots(1, len(pursuers), figsize=(4.2 * len(pursuers), 3.4), squeeze=False)
    top = max(float(np.percentile(r.closest, 99)) for r in results)
    bins = np.linspace(0.0, max(top, 1.0), 41)
    for ax, policy in zip(axes[0], pursuers, strict=True):
        for r in results:
            if r.pursuer != policy:
                continue
            colour = "tab:blue" if r.safety == "filter" else "tab:red"
            label = f"{r.safety}: {int(r.collided.sum())}/{r.collided.size} inside R"
            ax.hist(np.minimum(r.closest, bins[-1]), bins, color=colour, alpha=0.55, label=label)
            rc = r.collision_radius
        ax.axvline(rc, color="k", lw=1, ls="--")
        ax.set_title(f"pursuer: {policy}")
        ax.set_xlabel("closest approach [m]")
        ax.legend(fontsize=8)
    axes[0, 0].set_ylabel("encounters")
    fig.suptitle("Pair encounters through the simulator, starting in the victory domain")
    fig.tight_layout()
    return fig


def campaign_starts(results):
    """Start positions of the intruder in the UAV's frame, coloured by outcome without the filter."""
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    off = [r for r in results if r.safety == "off"]
    r = off[0] if off else results[0]
    hit = r.collided
    ax.scatter(r.start[~hit, 0], r.start[~hit, 1], s=4, c="tab:grey", label="no collision")
    ax.scatter(r.start[hit, 0], r.start[hit, 1], s=6, c="tab:red", label="collided")
    ax.set_aspect("equal")
    ax.set_xlabel("x_r ahead [m]")
    ax.set_ylabel("y_r left [m]")
    ax.set_title(f"starts; outcome with safety = {r.safety}, pursuer {r.pursuer}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def save_campaign_figures(folder: Path, results) -> list[Path]:
    return _save(
        {"campaign_closest.png": campaign_closest(results),
         "campaign_starts.png": campaign_starts(results)},
        folder,
    )  # fmt: skip
