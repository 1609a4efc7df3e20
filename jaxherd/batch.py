"""Batches of episodes: per-episode keys, vmapped rollouts, one compile per
(config, scenario, batch shape)."""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

from jaxherd import scenarios, sim
from jaxherd.types import OUTCOMES, Config, Obstacles, Params, Summary, make_params


def episode_key(seed, cell, episode):
    """The key of one episode, from (seed, cell index, episode index) alone.

    Every result is therefore the same whatever the chunking or the number of
    devices, and ``jaxherd run --seed S --cell C --episode E`` replays a row.
    """
    key = jax.random.key(jnp.asarray(seed, jnp.uint32))
    return jax.random.fold_in(jax.random.fold_in(key, cell), episode)


def episode(key, config: Config, params: Params, scenario: str = "paper"):
    """One episode from its key: ``(final_state, summary, frames)`` (not jitted)."""
    state = scenarios.scenario_state(scenario, key, config, params)
    return sim.rollout(key, state, config, params)


@partial(jax.jit, static_argnames=("config", "scenario"))
def episode_jit(key, config: Config, params: Params, scenario: str = "paper"):
    """Jitted :func:`episode`."""
    return episode(key, config, params, scenario)


SUB_BATCH = 64
"""Episodes stepped together in one vmapped block: their working set stays in
cache (a plain vmap over thousands of episodes falls out of it)."""

BLOCK = 25
"""Control periods between two early-exit checks."""


def _run_sub(keys, params: Params, config: Config, scenario: str) -> Summary:
    """Run ``[S]`` episodes in blocks of :data:`BLOCK` periods until all have ended.

    An ended episode is frozen by the step, so the extra periods of its block
    change nothing: the summaries equal those of a full-horizon scan.
    """
    states = jax.vmap(lambda k, p: scenarios.scenario_state(scenario, k, config, p))(keys, params)
    vstep = jax.vmap(lambda k, s, p: sim.step(k, s, config, p))
    n_blocks = -(-config.horizon // BLOCK)

    def cond(carry):
        s, i = carry
        return (i < n_blocks) & jnp.any(s.alive)

    def body(carry):
        s, i = carry
        s = jax.lax.fori_loop(0, BLOCK, lambda _, s: vstep(keys, s, params), s)
        return s, i + 1

    final, _ = jax.lax.while_loop(cond, body, (states, jnp.zeros((), jnp.int32)))
    return jax.vmap(lambda s: sim.summarize(s, config))(final)


def _run_local(keys, params: Params, config: Config, scenario: str, sub_batch: int) -> Summary:
    """Run a batch on one device as a sequence (``lax.map``) of sub-batches.

    The batch is padded to whole sub-batches of exactly ``sub_batch``: XLA's
    vectorised code differs in the last bits between shapes, and a chaotic
    episode amplifies that, so every episode must see the same shape for its
    result to be independent of the batch it came in.
    """
    n = keys.shape[0]
    sub = sub_batch
    pad = (-n) % sub

    def padded(x):
        fill = jnp.broadcast_to(x[:1], (pad,) + x.shape[1:])
        x = jnp.concatenate([x, fill]) if pad else x
        return x.reshape((-1, sub) + x.shape[1:])

    out = jax.lax.map(lambda kp: _run_sub(kp[0], kp[1], config, scenario),
                      (padded(keys), jax.tree.map(padded, params)))
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:])[:n], out)


@partial(jax.jit, static_argnames=("config", "scenario", "sub_batch"))
def run_batch(keys, config: Config, params: Params, scenario: str = "paper",
              sub_batch: int = SUB_BATCH) -> Summary:
    """Summaries of a batch of episodes, with early exit.

    The batch is split over all local devices (when its size divides evenly),
    and on each device into sub-batches of ``sub_batch`` episodes stepped in
    blocks until every episode of the sub-batch has ended. Each episode's
    result depends on its key and parameters alone.

    Args:
      keys: ``[B]`` PRNG keys, one per episode.
      config: static configuration (``record`` must be False).
      params: :class:`Params` whose every leaf has a leading batch axis ``B``
        (use :func:`broadcast_params` for one shared value).
      scenario: a name in :data:`jaxherd.scenarios.SCENARIOS`.
      sub_batch: episodes stepped together (static).

    Returns:
      A :class:`Summary` of ``[B]`` arrays.
    """
    if config.record:
        raise ValueError("run_batch returns summaries only: use a Config with record=False")
    local = partial(_run_local, config=config, scenario=scenario, sub_batch=sub_batch)
    devices = jax.devices()
    if len(devices) == 1 or keys.shape[0] % len(devices):
        return local(keys, params)
    mesh = Mesh(np.array(devices), ("batch",))
    sharded = jax.shard_map(local, mesh=mesh, in_specs=(P("batch"), P("batch")),
                            out_specs=P("batch"), check_vma=False)
    return sharded(keys, params)


def broadcast_params(params: Params, batch: int) -> Params:
    """Give every leaf of ``params`` a leading batch axis of size ``batch``."""
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + jnp.shape(x)), params)


class EpisodeResult(NamedTuple):
    """What :func:`simulate` returns."""

    summary: dict
    params: Params
    frames: sim.Frame | None
    obstacles: Obstacles


def simulate(scenario: str = "paper", seed: int = 0, cell: int = 0, episode_index: int = 0,
             config: Config | None = None, record: bool = False, **overrides):
    """Run one episode the way ``jaxherd run`` does.

    Args:
      scenario: scenario name.
      seed, cell, episode_index: the episode key (:func:`episode_key`), so a
        sweep row ``(seed, cell, episode)`` is replayed exactly.
      config: static configuration (default ``Config()``).
      record: also return the frames of every control period.
      **overrides: parameter values by :class:`Params` field name.

    Returns:
      An :class:`EpisodeResult`: the summary as a dict of Python scalars plus
      ``outcome_name``, the :class:`Params` used, the stacked
      :class:`jaxherd.sim.Frame` (None unless ``record``) and the obstacles.
    """
    config = Config() if config is None else config
    config = dataclasses.replace(config, record=record)
    params = make_params(**overrides)
    key = episode_key(seed, cell, episode_index)
    final, summary, frames = episode_jit(key, config, params, scenario)
    out = {k: v.item() for k, v in summary._asdict().items()}
    out["outcome_name"] = OUTCOMES[out["outcome"]]
    return EpisodeResult(out, params, frames, final.obstacles)
