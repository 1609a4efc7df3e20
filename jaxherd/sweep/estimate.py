"""The time a sweep will take: one calibration chunk, scaled to every chunk left.

A dry run of the local executor compiles and times chunk 0 of the first group
with chunks left, at a short horizon (:data:`CALIBRATION_HORIZON`), and scales
the time per control period to every chunk not yet on disk, plus one compile
per static group. O(groups + chunks done), whatever the number of chunks.
"""

from __future__ import annotations

import collections
import dataclasses
import time

import jax

from jaxherd.sweep.execute import batch_sharding, run_chunk
from jaxherd.sweep.plan import Group, Plan, parse_chunk_name

CALIBRATION_HORIZON = 200
"""Control periods of the calibration chunk (at most; a shorter horizon is kept)."""
WEEK_S = 7 * 24 * 3600.0
"""A dry run's estimate above this is printed with a warning."""


def estimate(plan: Plan, done: set, chunks: dict | None = None) -> float:
    """Seconds to run every chunk not in ``done``: one compile per group plus
    chunks scaled from a short-horizon calibration of the first chunk to run.
    O(groups + done), whatever the number of chunks.

    ``chunks`` (group index -> chunks to run) replaces the plan's count, e.g. an
    adaptive sweep's worst case (:func:`jaxherd.sweep.adaptive.worst_case_chunks`)."""
    if chunks is not None:
        left = chunks
    else:
        done_in = collections.Counter(parse_chunk_name(plan, name)[0].index for name in done)
        left = {g.index: plan.num_chunks(g) - done_in[g.index] for g in plan.groups}
    groups = [g for g in plan.groups if left[g.index]]
    if not groups:
        return 0.0
    compile_s, per_period = calibrate(plan, groups[0])
    return len(groups) * compile_s + sum(per_period * g.config.horizon * left[g.index] for g in groups)


def calibrate(plan: Plan, group: Group) -> tuple[float, float]:
    """``(compile seconds, seconds per control period of one chunk)``: chunk 0 of
    ``group`` run twice at a horizon of at most :data:`CALIBRATION_HORIZON`."""
    cal = dataclasses.replace(group.config, horizon=min(group.config.horizon, CALIBRATION_HORIZON))
    cells, episodes, _ = plan.chunk(group, 0)
    sharding = batch_sharding()
    t0 = time.perf_counter()
    jax.block_until_ready(run_chunk(plan, cal, cells, episodes, sharding))
    t1 = time.perf_counter()
    jax.block_until_ready(run_chunk(plan, cal, cells, episodes, sharding))
    t2 = time.perf_counter()
    return max(t1 - t0 - (t2 - t1), 0.0), (t2 - t1) / cal.horizon
