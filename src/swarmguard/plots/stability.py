"""Figures of the stability analysis: the eigenvalues in the complex plane and a sweep."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ._style import _save, plt

if TYPE_CHECKING:
    from ..stability import StabilityResult

__all__ = ["eigenvalue_figure", "save_eigenvalue_figure", "save_sweep_figure", "sweep_figure"]


def eigenvalue_figure(result: StabilityResult, title: str = ""):
    """The reduced eigenvalues in the complex plane (symmetry zeros drawn apart, as open rings)."""
    fig, ax = plt.subplots(figsize=(6.0, 4.5), constrained_layout=True)
    mu = result.eigenvalues
    colours = {"decaying": "tab:blue", "growing": "tab:red", "centre": "tab:orange",
               "neutral": "tab:gray"}  # fmt: skip
    for kind, col in colours.items():
        sel = np.array([k == kind for k in result.kinds], bool)
        if sel.any():
            ax.plot(mu.real[sel], mu.imag[sel], "x", color=col, ms=8, mew=1.8, label=kind)
    if result.symmetry:
        ax.plot([0], [0], "o", mfc="none", mec="k", ms=12,
                label=f"symmetry ({len(result.symmetry)}, set apart)")  # fmt: skip
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axhline(0.0, color="k", lw=0.5, alpha=0.5)
    ax.set_xlabel("Re μ [1/s]")
    ax.set_ylabel("Im μ [1/s]")
    ax.set_title(title or f"{result.verdict}; slowest decay rate {result.decay_rate:.4g} 1/s")
    if not result.equilibrium.converged:
        ax.text(0.5, 0.5, result.verdict, transform=ax.transAxes, ha="center", va="center")
    else:
        ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    return fig


def sweep_figure(rows: list[dict], key: str, title: str = ""):
    """Largest real part against the swept parameter; values without a smooth equilibrium are
    marked along the axis by their verdict."""
    fig, ax = plt.subplots(figsize=(6.5, 4.0), constrained_layout=True)
    x = np.array([r[key] for r in rows])
    y = np.array([r["max_real"] for r in rows])
    ax.plot(x, y, "o-", color="tab:blue", ms=4, label="max Re μ (symmetry modes set apart)")
    marks = {"non-smooth": ("tab:orange", "s"), "no equilibrium": ("tab:red", "x")}
    for verdict, (col, m) in marks.items():
        sel = np.array([r["verdict"] == verdict for r in rows])
        if sel.any():
            ax.plot(x[sel], np.zeros(sel.sum()), m, color=col, label=verdict)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel(key)
    ax.set_ylabel("largest real part [1/s]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def save_eigenvalue_figure(folder, res: StabilityResult, name: str = "") -> list[Path]:
    """Write ``stability_eigenvalues.png`` (:func:`eigenvalue_figure`) into ``folder``."""
    fig = eigenvalue_figure(
        res, f"{name}: {res.verdict}, largest Re μ = {-res.decay_rate:.4g} 1/s" if name else ""
    )
    return _save({"stability_eigenvalues.png": fig}, folder, dpi=120)


def save_sweep_figure(folder, rows: list[dict], key: str, name: str = "") -> list[Path]:
    """Write ``stability_sweep.png`` (:func:`sweep_figure`) into ``folder``."""
    fig = sweep_figure(rows, key, f"{name}: largest real part against {key}")
    return _save({"stability_sweep.png": fig}, folder, dpi=120)
