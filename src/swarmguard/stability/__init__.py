"""Stability of the swarm by eigenvalues: the seed's §4.3 (eqs 47–71), rebuilt for the model as
implemented and checked against the simulator.

Two halves (the derivation is written out in ``docs/stability.md``):

- **Closed forms** (:mod:`.closed_form`). :func:`pair_analysis` gives the relative equilibrium of
  two members (a ring: both on one circle, turning at one rate) and its eigenvalues as functions of
  V, k_psi, k_gamma, the distance and the weights. :func:`ring_analysis` gives the n-member result:
  the seed's virtual-member (centroid) reduction, and the exact spectrum of the regular ring under
  cohesion.
- **Numbers from the simulator.** :func:`vector_field` (:mod:`.dynamics`) is the closed-loop dynamics
  that :func:`swarmguard.simulate.step` integrates (its rule, blend and saturated-rate stages,
  called as they are). In :mod:`.numeric`, :func:`find_equilibrium` solves for a relative
  equilibrium (a rigid rotation plus translation of the whole swarm), :func:`jacobian`
  differentiates the co-moving field by central differences and :func:`analyse` reduces it by the
  symmetry modes (translation, common rotation), classifies the rest and gives a verdict.

:mod:`.sweep` varies one parameter, :mod:`.report` writes what the command prints; the figures are
in :mod:`swarmguard.plots.stability` (``save_eigenvalue_figure`` and ``save_sweep_figure`` are
reachable from here too, imported only when asked for, so this package never needs matplotlib).

State vectors are flat: planar ``[x (N), y (N), psi (N)]``; 3-D ``[x, y, z, psi, gamma]`` (m, rad).
Rates are per second. Eigenvalues are in 1/s (continuous time).
"""

from __future__ import annotations

from .closed_form import PairAnalysis, RingAnalysis, pair_analysis, ring_analysis
from .dynamics import (
    ANALYSED_RULES,
    StabilityCase,
    case,
    case_from_scenario,
    comoving_field,
    vector_field,
)
from .numeric import (
    VERDICTS,
    Equilibrium,
    StabilityResult,
    analyse,
    find_equilibrium,
    fit_rate,
    guess,
    jacobian,
    simulated_decay,
    stability,
    symmetry_basis,
)
from .report import report_lines, summary, sweep_lines
from .sweep import SWEEP_KEYS, parse_sweep, sweep

__all__ = [
    "ANALYSED_RULES",
    "SWEEP_KEYS",
    "VERDICTS",
    "Equilibrium",
    "PairAnalysis",
    "RingAnalysis",
    "StabilityCase",
    "StabilityResult",
    "analyse",
    "case",
    "case_from_scenario",
    "comoving_field",
    "find_equilibrium",
    "fit_rate",
    "guess",
    "jacobian",
    "pair_analysis",
    "parse_sweep",
    "report_lines",
    "ring_analysis",
    "simulated_decay",
    "stability",
    "summary",
    "sweep",
    "sweep_lines",
    "symmetry_basis",
    "vector_field",
]

#: the figure writers, from :mod:`swarmguard.plots.stability` (matplotlib is imported on first use)
_FIGURES = ("save_eigenvalue_figure", "save_sweep_figure")


def __getattr__(name: str):
    if name in _FIGURES:
        from ..plots import stability as figures

        return getattr(figures, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
