"""Batches of episodes: per-episode keys, vmapped rollouts, one compile per
(config, scenario, batch shape)."""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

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


@partial(jax.jit, static_argnames=("config", "scenario"))
def run_batch(keys, config: Config, params: Params, scenario: str = "paper") -> Summary:
    """Summaries of a batch of episodes.

    Args:
      keys: ``[B]`` PRNG keys, one per episode.
      config: static configuration (``record`` must be False).
      params: :class:`Params` whose every leaf has a leading batch axis ``B``
        (use :func:`broadcast_params` for one shared value).
      scenario: a name in :data:`jaxherd.scenarios.SCENARIOS`.

    Returns:
      A :class:`Summary` of ``[B]`` arrays.
    """
    if config.record:
        raise ValueError("run_batch returns summaries only: use a Config with record=False")

    def one(key, p):
        return episode(key, config, p, scenario)[1]

    return jax.vmap(one)(keys, params)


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
