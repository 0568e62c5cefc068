"""Every figure of the package, drawn from recorded or computed data only (matplotlib, Agg backend).

One module per family: :mod:`.run` (one run), :mod:`.encounter` (seed Figs 3–5), :mod:`.encounters`
(generated encounters), :mod:`.domain`
(the cognitive security domain), :mod:`.campaign` (the safety campaign), :mod:`.stability` (the
eigenvalue analysis), :mod:`.runtime` (seed Fig. 7) and :mod:`.scale` (seed Fig. 6); :mod:`._style`
holds what they share.
Only this package imports matplotlib; the modules that compute import it from here, when they
draw.
"""

from __future__ import annotations

from ._style import SWARM_COLOURS
from .campaign import save_campaign_figures
from .domain import save_domain_figures
from .encounter import save_encounter_figures
from .encounters import save_encounters_figures
from .run import save_run_figures
from .runtime import save_runtime_figure
from .scale import save_scale_figures
from .stability import save_eigenvalue_figure, save_sweep_figure

__all__ = [
    "SWARM_COLOURS",
    "save_campaign_figures",
    "save_domain_figures",
    "save_eigenvalue_figure",
    "save_encounter_figures",
    "save_encounters_figures",
    "save_run_figures",
    "save_runtime_figure",
    "save_scale_figures",
    "save_sweep_figure",
]
