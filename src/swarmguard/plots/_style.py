"""What the figures share: matplotlib on the Agg backend (no display), the swarm colours, and
writing a set of figures into a folder."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

__all__ = ["SWARM_COLOURS", "plt"]

#: swarm 1 blue, swarm 2 red, as in the seed's figures 3-4; then the default cycle
SWARM_COLOURS = ["tab:blue", "tab:red", "tab:green", "tab:orange", "tab:purple", "tab:brown"]


def _colour(s: int) -> str:
    return SWARM_COLOURS[s % len(SWARM_COLOURS)]


def _save(figs: dict, folder: Path, dpi: float | None = None) -> list[Path]:
    """Write each figure as ``folder/<name>`` (at ``dpi``; None: the figure's own) and close it."""
    paths = []
    for name, fig in figs.items():
        path = Path(folder) / name
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        paths.append(path)
    return paths
