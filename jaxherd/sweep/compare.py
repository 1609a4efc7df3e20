"""Paired statistics of a sweep with a controller axis (``[sweep] compare``).

The controllers of one point meet the same episodes (a cell's key index,
:func:`jaxherd.sweep.plan.key_cells`, leaves the controller axes out), so episode
``e`` of two cells of one point is one world and one attacker, and their
success difference is estimated from the pairs (common random numbers):
:func:`jaxherd.stats.paired_difference`, Newcombe's interval.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from jaxherd import io
from jaxherd.stats import paired_difference

COMPARE_COLUMNS = ("compare_cell", "n10", "n01", "success_diff", "diff_ci_low", "diff_ci_high")
"""Cells-table columns of a spec with ``compare``."""


def reference_cells(plan) -> np.ndarray:
    """``[n_cells]`` int64: the cell each cell is compared with: the one of the ``compare``
    controller at the same point (the same key index and the same other controller settings)."""
    spec = plan.spec
    axis = spec.compare_axis
    others = [a for a in spec.controller_axes if a != axis]
    keys = plan.key_cells

    def signature(c):
        return json.dumps([int(keys[c]), *[plan.values[c][a] for a in others]])

    ref = {signature(c): c for c, v in enumerate(plan.values) if str(v[axis]) == spec.compare}
    return np.asarray([ref[signature(c)] for c in range(len(plan.values))], np.int64)


def paired_columns(plan, table: pd.DataFrame, episodes_dir) -> pd.DataFrame:
    """``table`` with :data:`COMPARE_COLUMNS`: each cell against the cell of the ``compare``
    controller at its point, episode ``e`` paired with episode ``e``.

    Returns:
      ``table`` with ``compare_cell`` (the reference cell), ``n10`` (pairs where this cell
      succeeded and the reference failed), ``n01`` (the other way), ``success_diff`` (this
      cell's success rate minus the reference's) and its paired 95 % interval
      ``diff_ci_low``, ``diff_ci_high`` (NaN in the reference's own row).
    """
    ep = io.read_parquet(episodes_dir, columns=["cell", "episode", "success"])
    ep = ep.sort_values(["cell", "episode"])
    success = ep["success"].to_numpy(bool).reshape(len(plan.values), plan.spec.episodes_per_cell)
    ref = reference_cells(plan)
    x, y = success, success[ref]
    n11, n10, n01, n00 = ((x & y).sum(1), (x & ~y).sum(1), (~x & y).sum(1), (~x & ~y).sum(1))
    diff, low, high = paired_difference(n11, n10, n01, n00)
    own = ref == np.arange(len(ref))
    out = table.copy()
    out["compare_cell"] = ref
    out["n10"] = n10.astype(np.int64)
    out["n01"] = n01.astype(np.int64)
    out["success_diff"] = diff
    out["diff_ci_low"] = np.where(own, np.nan, low)
    out["diff_ci_high"] = np.where(own, np.nan, high)
    return out
