"""Parameter sweeps: a spec becomes chunked, device-sharded, resumable Monte-Carlo
runs and two parquet tables.

The cells (the Cartesian product of the spec's axes) are grouped by static
:class:`jaxherd.types.Config`; each group's ``cells x episodes`` are flattened
(cell-major) into chunks of one fixed size, the last one padded, so each group
compiles :func:`jaxherd.batch.run_batch` once. Every episode's key comes from
``(seed, key_cell, episode)`` alone (the key index leaves out the controller axes:
the controllers of one point meet the same episodes) (:func:`jaxherd.batch.episode_key`), so the
tables are bit-identical whatever the chunk size or the number of devices, for
one lane count (``lanes``, recorded in the manifest) on one platform.

Output directory::

    DIR/manifest.json             versions, devices, spec hash, chunk size, lanes, chunks done
    DIR/spec.toml                 the spec, byte for byte
    DIR/episodes/part-GGGG-CCCCCC.parquet   one file per (static group, chunk)
    DIR/episodes/part-LNN-RNNNN-GGGG-CCCCCC.parquet   adaptive: per (level, round, group, chunk)
    DIR/cells.parquet             one row per cell, rebuilt from every chunk file
    DIR/adversary/cell-CCCCCC.json   the worst-case search of each cell (spec ``adversary`` only)
    DIR/.lock                     held while a sweep runs there (a second one is refused)

Chunk files are written atomically, and a rerun skips those that exist: an
interrupted sweep is finished by running the same command again. ``DIR`` may be
a URL (``s3://...``, ``file:///...``; see :mod:`jaxherd.io`), and the chunks
may run as Ray tasks (:mod:`jaxherd.executors`): the same files, the same bits.

One concept a file; everything below is importable from ``jaxherd.sweep`` (each name
is imported from its module on first use, so importing one module of the package
runs no other):

- ``run.py``: :func:`run_sweep` and its :class:`SweepReport` (plan, check,
  lock, run the chunks through an executor, write the tables).
- ``plan.py``: :class:`Group`, :class:`Plan`, :class:`Round`, :func:`plan_sweep`,
  :func:`chunk_name`, the per-cell table and :data:`REPLAY_STATICS`.
- ``adaptive.py``: an adaptive sweep's rounds (:func:`run_rounds`), its
  refinement (:func:`refine_cells`), worst case and decision columns
  (``[sweep] adaptive``; docs/adaptive.md).
- ``execute.py``: one chunk simulated and written (:func:`write_chunk`) and
  the local pipeline behind :class:`jaxherd.executors.LocalExecutor`; the
  executors themselves (local and Ray, one :class:`jaxherd.executors.Executor`
  interface) are :mod:`jaxherd.executors`.
- ``tables.py``: the episodes rows, :func:`cells_table`, :func:`adversary_columns`.
- ``compare.py``: the paired columns of ``[sweep] compare`` (:func:`paired_columns`).
- ``directory.py``: the manifest, resume (:func:`existing_chunks`), the
  refusals (:class:`SweepDirError`) and the run's lock (:class:`SweepLockError`).
- ``estimate.py``: a dry run's time estimate from one calibration chunk.
- ``reproduce.py``: :func:`replay` and :func:`replay_command` of a table row.
- ``progress.py``: :class:`Progress`, the episodes/rate/ETA line.

The statistics (:func:`wilson_interval`, pooling of cells) are
:mod:`jaxherd.stats`, shared with the plots.
"""

from jaxherd.lazy import lazy_names

_API = {
    "jaxherd.stats": ("Z95", "wilson_interval"),
    "jaxherd.sweep.adaptive": ("decision_columns", "refine_cells", "run_rounds", "worst_case_episodes"),
    "jaxherd.sweep.compare": ("COMPARE_COLUMNS", "paired_columns", "reference_cells"),
    "jaxherd.sweep.directory": ("LOCK_NAME", "SweepDirError", "SweepLockError", "existing_chunks"),
    "jaxherd.sweep.estimate": ("CALIBRATION_HORIZON", "WEEK_S"),
    "jaxherd.sweep.execute": ("run_chunk", "write_chunk"),
    "jaxherd.sweep.plan": ("REPLAY_STATICS", "Group", "Plan", "Round", "chunk_name", "plan_sweep",
                           "strategy_label"),
    "jaxherd.sweep.progress": ("Progress",),
    "jaxherd.sweep.reproduce": ("replay", "replay_command"),
    "jaxherd.sweep.run": ("SweepReport", "run_sweep"),
    "jaxherd.sweep.tables": ("ADVERSARY_COLUMNS", "CELL_ONLY", "SUMMARY_COLUMNS", "adversary_columns",
                             "cells_table", "episode_rows"),
}
_SUBMODULES = ("adaptive", "compare", "directory", "estimate", "execute", "plan", "progress", "reproduce",
               "run", "tables")
_MODULE_OF, __getattr__, __dir__ = lazy_names(__name__, _API, _SUBMODULES)

__all__ = [
    "ADVERSARY_COLUMNS", "CALIBRATION_HORIZON", "CELL_ONLY", "COMPARE_COLUMNS", "LOCK_NAME",
    "REPLAY_STATICS", "SUMMARY_COLUMNS", "WEEK_S", "Z95", "Group", "Plan", "Progress", "Round",
    "SweepDirError", "SweepLockError", "SweepReport", "adversary_columns", "cells_table", "chunk_name",
    "decision_columns", "episode_rows", "existing_chunks", "paired_columns", "plan_sweep",
    "reference_cells", "refine_cells", "replay", "replay_command", "run_chunk", "run_rounds", "run_sweep",
    "strategy_label", "wilson_interval", "worst_case_episodes", "write_chunk",
]

