"""Figures of the safety campaign through the simulator: closest approaches and start positions."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._style import _save, plt

__all__ = ["campaign_closest", "campaign_starts", "save_campaign_figures"]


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
