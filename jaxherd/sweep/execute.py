"""Running a sweep's chunks: one chunk simulated and written, and the local pipeline.

A chunk's keys come from ``(seed, key index, episode)`` alone
(:func:`jaxherd.batch.episode_key`; the key index of a cell is
:func:`jaxherd.sweep.plan.key_cells`, shared by the controllers of one point) and run through
:func:`jaxherd.batch.run_batch` with the plan's lane count, sharded over the
given devices: the rows are the same whoever runs the chunk.
:func:`write_chunk` is what one Ray task does
(:class:`jaxherd.executors.RayExecutor`); :func:`run_local` is what
:class:`jaxherd.executors.LocalExecutor` does.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxherd import io
from jaxherd.batch import episode_key, run_batch
from jaxherd.sweep.plan import Group, Plan
from jaxherd.sweep.tables import episode_rows
from jaxherd.types import Config, Summary, pack_params

_keys = jax.jit(jax.vmap(episode_key, in_axes=(None, 0, 0)))


def batch_sharding(devices=None) -> NamedSharding:
    """The chunk's batch axis split over ``devices`` (default: every device)."""
    devices = jax.devices() if devices is None else devices
    return NamedSharding(Mesh(np.asarray(devices), ("batch",)), P("batch"))


def run_chunk(plan: Plan, config: Config, cells, episodes, sharding) -> Summary:
    """Dispatch one chunk (asynchronously) on the sharded batch axis."""
    keys = jax.device_put(_keys(np.uint32(plan.spec.seed), plan.key_cells[cells].astype(np.int32), episodes),
                          sharding)
    params = jax.device_put(pack_params({f: v[cells] for f, v in plan.params.items()}), sharding)
    return run_batch(keys, config, params, plan.spec.scenario, lanes=plan.lanes)


def _launch(plan: Plan, group: Group, k: int, sharding):
    cells, episodes, valid = plan.chunk(group, k)
    summary = run_chunk(plan, group.config, cells, episodes, sharding)
    return group, k, cells[:valid], episodes[:valid], summary


def _finish(plan: Plan, pending, episodes_dir) -> int:
    """Wait for a launched chunk, write its rows; returns the number of episodes."""
    group, k, cells, episodes, summary = pending
    io.write_parquet(episodes_dir / plan.chunk_name(group, k), episode_rows(plan, cells, episodes, summary))
    return len(cells)


def write_chunk(plan: Plan, group: Group, k: int, episodes_dir, devices=None) -> int:
    """Simulate chunk ``k`` of ``group`` and write its file (what one Ray task does).

    Args:
      plan: from :func:`jaxherd.sweep.plan_sweep`.
      group, k: the chunk, one of ``plan.tasks()``.
      episodes_dir: ``DIR/episodes``, a :class:`pathlib.Path` or a :class:`jaxherd.io.FsPath`.
      devices: devices to shard the chunk over (default: all); their count must
        divide ``plan.chunk_size``.

    Returns:
      The number of episodes written.
    """
    return _finish(plan, _launch(plan, group, k, batch_sharding(devices)), episodes_dir)


def run_local(plan: Plan, todo: list, episodes_dir):
    """Run ``todo`` on the local devices, the next chunk dispatched before the last one is
    written; yields each chunk's episode count as its file lands."""
    sharding = batch_sharding()
    pending = None
    for task in [*todo, None]:
        launched = _launch(plan, *task, sharding) if task is not None else None
        if pending is not None:
            yield _finish(plan, pending, episodes_dir)
        pending = launched
