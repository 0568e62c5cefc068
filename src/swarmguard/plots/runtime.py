"""The figure of simulation 3 (seed Fig. 7): decision-cycle time against the number of UAVs."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ._style import _save, plt

if TYPE_CHECKING:
    from ..experiments.runtime import Measurement

__all__ = ["runtime_figure", "save_runtime_figure"]


def runtime_figure(measurements: Sequence[Measurement]):
    """Fig. 7: median decision-cycle time against N (log time axis; bars: 10th–90th percentile);
    left N <= 20, right every N (log-log)."""
    styles = {
        "overall": ("tab:blue", "o"),
        "member": ("tab:green", "s"),
        "mpc-central": ("tab:red", "^"),
        "mpc-distributed": ("tab:orange", "v"),
    }
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    for ax, small in zip(axes, (True, False), strict=True):
        for c in dict.fromkeys(m.controller for m in measurements):
            ms = sorted((m for m in measurements if m.controller == c), key=lambda m: m.n)
            if small:
                ms = [m for m in ms if m.n <= 20]
            if not ms:
                continue
            n = np.array([m.n for m in ms])
            t = np.array([np.percentile(m.cycle_times * 1e3, [10, 50, 90]) for m in ms])
            colour, marker = styles.get(c, ("k", "x"))
            ax.errorbar(
                n, t[:, 1], yerr=[t[:, 1] - t[:, 0], t[:, 2] - t[:, 1]], color=colour,
                marker=marker, capsize=3, label=c,
            )  # fmt: skip
        ax.set_yscale("log")
        ax.set_xlabel("number of UAVs N")
        ax.set_ylabel("decision cycle [ms] (median, 10-90 %)")
        ax.grid(True, which="both", alpha=0.3)
        if not small:
            ax.set_xscale("log")
        ax.set_title("N = 2 ... 20" if small else "all N (log-log)")
        ax.axhline(25.0, color="grey", ls=":", lw=1)
        ax.legend(fontsize=8)
    fig.suptitle("Simulation 3 (seed Fig. 7): run time of one decision cycle for the whole swarm")
    fig.tight_layout()
    return fig


def save_runtime_figure(folder, measurements: Sequence[Measurement]) -> list[Path]:
    """Write ``fig7_runtime.png`` (:func:`runtime_figure`) into ``folder``."""
    return _save({"fig7_runtime.png": runtime_figure(measurements)}, folder, dpi=120)
