"""Robustness studies at scale: a grid of scenarios x many seeds, run on Dask, resumable.

A *study* (a TOML file, or a built-in id from ``src/quadwind/studies/``) names a base
scenario, fixed overrides, the grid axes to vary, random dispersions, the metrics to keep
and the summaries to draw; ``docs/sweeps.md`` describes the schema.  :func:`run_sweep`
expands it into grid points, cuts each point's seeds into chunks, runs every chunk as one
Dask task (one :func:`quadwind.runs.batch.simulate_batch` call), and writes one Parquet file per
finished chunk under ``DIR/results/``.

Keys and resuming
    The *study hash* is the SHA-256 of the canonical JSON of the study (all tables but
    ``[summary]``), the fully resolved base configuration, the code of the plug-in models
    flown, the package version and the metrics version.  A chunk's key hashes the study
    hash, the chunk's grid values and its run range; its file name carries the key.  A
    rerun skips every chunk whose file exists, so an interrupted sweep resumes where it
    stopped.  ``DIR/study.json`` records the hash and the chunk size: a different study in
    the same ``DIR`` is refused unless ``force``.

Seeds
    Every grid point runs runs ``0 .. seeds-1`` of a batch with base seed ``[study] seed``:
    the same turbulence and the same dispersion draws at every grid point (common random
    numbers), so controllers and wind speeds are compared on identical gusts.

Dask is imported only inside :func:`run_sweep`.  The job is split by step: :mod:`.study`
(reading and validating the study), :mod:`.execute` (chunks on Dask, results, resuming),
:mod:`.summary` (SUMMARY.md and its figures).
"""

from .execute import SweepOutcome, auto_chunk, plan_chunks, read_results, run_chunk, run_sweep
from .study import Study, builtin_study_names, load_study, replay_command, replay_sets
from .summary import bootstrap_median, point_stats, wilson, write_summary

__all__ = [
    "Study",
    "SweepOutcome",
    "auto_chunk",
    "bootstrap_median",
    "builtin_study_names",
    "load_study",
    "plan_chunks",
    "point_stats",
    "read_results",
    "replay_command",
    "replay_sets",
    "run_chunk",
    "run_sweep",
    "wilson",
    "write_summary",
]
