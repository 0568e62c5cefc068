"""Studies at scale: many cases over a grid of parameters and seeds, on Dask, losing none.

From Python (a notebook)::

    from swarmguard import sweep

    study = sweep.load_study("study.toml")                  # validated; every case's scenario too
    sweep.run_study(study, "results/s", workers=2)         # a LocalCluster of 2 one-thread workers
    sweep.run_study(study, "results/s", scheduler="tcp://10.0.0.5:8786")   # an existing cluster
    df = sweep.load_results("results/s")                    # pandas, one row per case
    ds = sweep.load_dataset("results/s")                    # xarray, over the grid axes and seed

- ``study.py``: the study file, its cases and their keys (a hash of each case's meaning);
- ``engine.py``: where cases run (local cluster, a cluster's address, or a plain loop);
- ``store.py``: the Parquet store (one file per finished case), restarts, changed studies;
- ``measures.py``: what a study file's case reports (the run's summary, or its stable scale).

Other experiments put their own case functions on the same engine with
:func:`~swarmguard.sweep.engine.map_cases` (a list of ``(key, payload)``, results by key).
"""

from .engine import (
    SERIAL,
    CaseFailed,
    LocalStart,
    SchedulerError,
    batch_size,
    call_case,
    check_scheduler,
    map_cases,
    map_values,
)
from .measures import MEASURES, run_case
from .store import StudyChanged, is_store, load_dataset, load_results, run_study, stored_rows
from .study import Case, Study, case_key, load_study, read_study, study_from_dict

__all__ = [
    "MEASURES",
    "SERIAL",
    "Case",
    "CaseFailed",
    "LocalStart",
    "SchedulerError",
    "Study",
    "StudyChanged",
    "batch_size",
    "call_case",
    "case_key",
    "check_scheduler",
    "is_store",
    "load_dataset",
    "load_results",
    "load_study",
    "map_cases",
    "map_values",
    "read_study",
    "run_case",
    "run_study",
    "stored_rows",
    "study_from_dict",
]
