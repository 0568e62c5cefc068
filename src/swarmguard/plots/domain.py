"""Figures of the cognitive security domain: slices of its sets, and the safe turn-rate interval
along a line of relative states."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._style import _save, plt

__all__ = ["domain_slices", "safe_interval_line", "save_domain_figures"]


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
