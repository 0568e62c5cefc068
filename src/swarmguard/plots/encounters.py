"""Figures of the generated encounters: collision rate (95 % Wilson bars) and route completion per
setting, and the worst encounters drawn as trajectories."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._style import _colour, _save, plt

__all__ = ["encounters_rates", "encounters_worst", "save_encounters_figures"]


def _label(r) -> str:
    return f"{r['mechanism']}\n{r['safety']}"


def encounters_rates(rows: list[dict]):
    """Collision rate with its 95 % Wilson interval, and the share of swarms that completed their
    route within 1.5x the undisturbed time, per family and setting."""
    families = list(dict.fromkeys(r["family"] for r in rows))
    fig, axes = plt.subplots(len(families), 2, figsize=(10, 3.2 * len(families)), squeeze=False)
    for (ax_c, ax_l), fam in zip(axes, families, strict=True):
        rs = [r for r in rows if r["family"] == fam]
        x = np.arange(len(rs))
        rate = np.array([r["collision_rate"] for r in rs])
        err = np.array([[r["collision_rate"] - r["rate_lo95"], r["rate_hi95"] - r["collision_rate"]]
                        for r in rs]).T  # fmt: skip
        colours = ["tab:blue" if r["safety"] == "filter" else "tab:red" for r in rs]
        ax_c.bar(x, rate, color=colours, alpha=0.7)
        ax_c.errorbar(x, rate, yerr=err, fmt="none", ecolor="k", capsize=4)
        ax_c.set_ylim(0, 1.05)
        ax_c.set_ylabel("collision rate")
        ax_c.set_title(f"{fam}: encounters with a collision (95 % Wilson)", fontsize=9)
        done = [r["completed_in_time"] for r in rs]
        ax_l.bar(x, np.nan_to_num(done), color=colours, alpha=0.7)
        ax_l.set_ylim(0, 1.05)
        ax_l.set_ylabel("swarms completed")
        ax_l.set_title(f"{fam}: route completed within 1.5x undisturbed", fontsize=9)
        for ax in (ax_c, ax_l):
            ax.set_xticks(x, [_label(r) for r in rs], fontsize=8)
    fig.tight_layout()
    return fig


def encounters_worst(flights):
    """The worst encounter of each setting (most colliding pairs, then closest), drawn from above:
    swarm members coloured by swarm, intruders black, colliding pairs marked."""
    flights = [f for f in flights if f.worst]
    cols = min(3, max(1, len(flights)))
    rows = int(np.ceil(len(flights) / cols)) or 1
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 4.2 * rows), squeeze=False)
    for ax in axes.flat:
        ax.set_axis_off()
    for ax, f in zip(axes.flat, flights, strict=False):
        ax.set_axis_on()
        m, (_t, pos, group, member, _pairs) = next(iter(f.worst.items()))
        groups = list(dict.fromkeys(group.tolist()))
        for u in range(pos.shape[1]):
            c = _colour(groups.index(group[u])) if member[u] else "k"
            ax.plot(pos[:, u, 0], pos[:, u, 1], color=c, lw=0.5 if member[u] else 1.2)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(
            f"{f.family} {f.mechanism}/{f.safety}: encounter {m}, {int(f.pairs[m])} pairs",
            fontsize=8,
        )
        ax.set_xlabel("x [m]", fontsize=8)
    fig.tight_layout()
    return fig


def save_encounters_figures(folder: Path, flights, rows: list[dict]) -> list[Path]:
    return _save(
        {"encounters_rates.png": encounters_rates(rows),
         "encounters_worst.png": encounters_worst(flights)},
        folder,
    )  # fmt: skip
