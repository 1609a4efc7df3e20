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

from jaxherd import controllers, scenarios, sim
from jaxherd.types import (
    CAPTURE,
    ESCORT,
    GENERAL_STRATEGIES,
    OUTCOMES,
    STRATEGIES,
    Config,
    Obstacles,
    Params,
    State,
    Summary,
)


def episode_key(seed, cell, episode):
    """The key of one episode, from (seed, cell key index, episode index) alone.

    Every result is therefore the same whatever the chunking or the number of
    devices, and ``jaxherd run --seed S --cell C --episode E`` replays a row. In a
    sweep ``cell`` is the cell's key index (``key_cell``,
    :func:`jaxherd.sweep.plan.key_cells`), shared by the controllers of one point.
    """
    key = jax.random.key(jnp.asarray(seed, jnp.uint32))
    return jax.random.fold_in(jax.random.fold_in(key, cell), episode)


def episode_keys(seed, cell, episodes):
    """The keys ``[E]`` of episodes ``episodes`` (an int array ``[E]``) of one cell (:func:`episode_key`)."""
    return jax.vmap(lambda e: episode_key(seed, cell, e))(np.asarray(episodes))


CPU_LANES = 64
"""Lanes (episodes stepped together in one vmapped block) on a CPU: their
working set stays in cache (a plain vmap over thousands of episodes falls out of it)."""

ACCELERATOR_LANES = 8192
"""Lanes on a GPU or TPU, which wants thousands of episodes in flight per device."""


def default_lanes(platform: str) -> int:
    """The lane count :func:`run_batch` uses on ``platform`` (``jax.devices()[0].platform``)
    unless told: :data:`CPU_LANES` on ``"cpu"``, :data:`ACCELERATOR_LANES` elsewhere."""
    return CPU_LANES if platform == "cpu" else ACCELERATOR_LANES


def resolve_lanes(lanes: int | None) -> int:
    """``lanes``, or :func:`default_lanes` of the default platform where None."""
    return default_lanes(jax.default_backend()) if lanes is None else lanes


def default_specialise(platform: str) -> bool:
    """Whether a sweep and the single-episode programs run the step specialised
    (:func:`specialised_config`) on ``platform`` unless told: not on ``"cpu"``, where
    the specialised program was measured no faster (docs/performance.md), and
    elsewhere, where every lane otherwise does every strategy's arithmetic."""
    return platform != "cpu"


def resolve_specialise(specialise: bool | None) -> bool:
    """``specialise``, or :func:`default_specialise` of the default platform where None."""
    return default_specialise(jax.default_backend()) if specialise is None else bool(specialise)


def specialised_config(config: Config, world: str, weights) -> Config:
    """``config`` with the step specialised to what a run can draw.

    ``Config.strategies`` becomes the strategies of positive weight in any row
    of ``weights`` (``Params.weights``, ``[S]`` or ``[B, S]``, concrete) and
    ``Config.obstacle_kinds`` the kinds world ``world`` can place
    (:data:`jaxherd.scenarios.WORLD_KINDS`). The specialised step computes
    the same controller; XLA fuses the smaller program differently, so its
    results round differently in the last bits (tests/test_sim.py holds the
    two to 1e-5 over one period).
    """
    drawn = np.any(np.asarray(weights) > 0, axis=tuple(range(np.ndim(weights) - 1)))
    strategies = tuple(name for name, used in zip(STRATEGIES, drawn, strict=True) if used)
    return dataclasses.replace(config, strategies=strategies or GENERAL_STRATEGIES,
                               obstacle_kinds=scenarios.WORLD_KINDS[world])


def run_config(config: Config, scenario: str, weights, specialise: bool | None = None) -> Config:
    """The config a run of ``scenario`` (name or spec path) compiles: ``config``
    specialised to ``weights`` and the scenario's world
    (:func:`specialised_config`) where :func:`resolve_specialise` of
    ``specialise`` says so, else ``config`` with every drawn strategy
    (:func:`with_drawn_strategies`)."""
    if not resolve_specialise(specialise):
        return with_drawn_strategies(config, weights)
    return specialised_config(config, scenarios.Scenario.load(scenario).world, weights)


def with_drawn_strategies(config: Config, weights) -> Config:
    """``config`` compiling every strategy of positive weight in any row of ``weights``
    (concrete) beside its own: the general step plus ``wander`` where it is drawn."""
    drawn = np.any(np.asarray(weights) > 0, axis=tuple(range(np.ndim(weights) - 1)))
    strategies = tuple(name for name, used in zip(STRATEGIES, drawn, strict=True)
                       if used or name in config.strategies)
    return dataclasses.replace(config, strategies=strategies)

BLOCK = 25
"""Control periods between two checks for ended episodes."""


def _placeholder(x):
    """A value of the shape and dtype of ``x`` (a ``ShapeDtypeStruct``), PRNG keys included."""
    if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
        return jnp.broadcast_to(jax.random.key(0), x.shape)
    return jnp.zeros(x.shape, x.dtype)


def _drain(start, advance, finished, store, total: int, lanes: int, count=None):
    """Run ``total`` episodes (``count`` of them) through ``lanes`` lanes fed from a queue.

    A lane holds one episode at a time; after every :data:`BLOCK` control
    periods (``advance``) the lanes whose episode is ``finished`` write
    ``store`` of it and take the next episode of the queue (``start``, before
    the next block; the lanes start empty), so a lane idles only when the
    queue is empty.

    Args:
      start: episode indices ``[lanes]`` -> lane carry (key, params, state).
      advance: lane carry -> lane carry after ``BLOCK`` periods.
      finished: lane carry -> ``[lanes]`` bool.
      store: lane carry -> the pytree kept of each finished episode.
      count: a traced episode count: episodes ``0 .. count - 1`` are run and the rest of the
        ``total`` rows left zero (one program for any count up to ``total``); None: all ``total``.

    Returns:
      ``store``'s pytree for every episode, ``[total, ...]``.
    """
    n = total if count is None else count
    lane_ep = jnp.arange(lanes)
    lane0 = jax.tree.map(_placeholder, jax.eval_shape(start, lane_ep))
    empty = jax.eval_shape(store, lane0)
    out = jax.tree.map(lambda x: jnp.zeros((total,) + x.shape[1:], x.dtype), empty)

    def cond(c):
        return jnp.any(c[0] < n)

    def body(c):
        lane_ep, next_ep, fresh, lane, out = c

        def refill(lane):  # the only call of start: a reset is compiled once
            pick = lambda a, b: jnp.where(fresh.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)  # noqa: E731
            return jax.tree.map(pick, start(jnp.minimum(lane_ep, n - 1)), lane)

        lane = jax.lax.cond(jnp.any(fresh), refill, lambda lane: lane, lane)
        lane = advance(lane)
        done = finished(lane) & (lane_ep < n)
        slot = jnp.where(done, lane_ep, total)  # out of range: dropped
        out = jax.tree.map(lambda o, v: o.at[slot].set(v, mode="drop"), out, store(lane))
        new_ep = next_ep + jnp.cumsum(done) - 1
        lane_ep = jnp.where(done, jnp.where(new_ep < n, new_ep, n), lane_ep)
        next_ep = next_ep + jnp.sum(done)
        return lane_ep, next_ep, done, lane, out

    carry = (lane_ep, jnp.asarray(lanes, lane_ep.dtype), jnp.ones(lanes, bool), lane0, out)
    return jax.lax.while_loop(cond, body, carry)[-1]


def two_queues(config: Config) -> bool:
    """Whether ``config``'s controller is stepped in two queues: the whole step while it
    captures, then its ``act_escort`` (False: a controller without one, the whole step
    throughout)."""
    return controllers.get(config.controller).act_escort is not None


def _run_local(keys, params: Params, config: Config, scenario: str, lanes: int) -> Summary:
    """Run a batch on one device, in two queues of ``lanes`` lanes (one for a controller
    without ``act_escort``).

    The first steps every episode with the whole step until its reported phase
    is escorting (or it has ended), holding it at the period that ended it; the
    second takes it from there with the escort-only step
    (:func:`jaxherd.sim.step_frame`'s ``escort_only``: the controller's ``act_escort``,
    for the dual-stage controller the same controller without the capture stage's
    work). Where the step changes is thus a property of the episode, not of
    the block it happened in. An ended episode is frozen by the step, so the
    rest of its block changes nothing: every summary equals that of a
    full-horizon scan. Lanes always have the same shape: XLA's vectorised code
    differs in the last bits between shapes and a chaotic episode amplifies
    that, so a fixed shape makes each result independent of the batch it came in.
    """
    n = keys.shape[0]
    pad = (-n) % lanes
    if pad:  # fewer episodes than lanes (or a ragged tail): repeat the first
        keys = jnp.concatenate([keys, jnp.broadcast_to(keys[:1], (pad,) + keys.shape[1:])])
        params = jax.tree.map(lambda x: jnp.concatenate([x, jnp.broadcast_to(x[:1], (pad,) + x.shape[1:])]),
                              params)
    total = n + pad
    vstate = jax.vmap(lambda k, p: scenarios.scenario_state(scenario, k, config, p))

    def capture_step(k, s, p):  # an episode past its capture stage waits for the second queue
        s1 = sim.step(k, s, config, p)
        return jax.tree.map(lambda a, b: jnp.where(s.stage == CAPTURE, a, b), s1, s)

    def escort_step(k, s, p):
        return sim.step(k, s, config, p, escort_only=True)

    def blocks(step):
        vstep = jax.vmap(step)

        def advance(lane):
            k, p, s = lane
            return k, p, jax.lax.fori_loop(0, BLOCK, lambda _, s: vstep(k, s, p), s)
        return advance

    def inputs(ep):
        return keys[ep], jax.tree.map(lambda x: x[ep], params)

    def start_capture(ep):
        k, p = inputs(ep)
        return k, p, vstate(k, p)

    def summaries(lane):
        return jax.vmap(lambda s: sim.summarize(s, config))(lane[2])

    if not two_queues(config):  # one queue, the whole step
        out = _drain(start_capture, blocks(lambda k, s, p: sim.step(k, s, config, p)),
                     lambda lane: ~lane[2].alive, summaries, total, lanes)
        return jax.tree.map(lambda x: x[:n], out)
    escort_start = _drain(start_capture, blocks(capture_step),
                          lambda lane: ~lane[2].alive | (lane[2].stage == ESCORT),
                          lambda lane: lane[2], total, lanes)
    out = _drain(lambda ep: inputs(ep) + (jax.tree.map(lambda x: x[ep], escort_start),),
                 blocks(escort_step), lambda lane: ~lane[2].alive, summaries, total, lanes)
    return jax.tree.map(lambda x: x[:n], out)


@partial(jax.jit, static_argnames=("config", "scenario", "lanes"))
def run_batch(keys, config: Config, params: Params, scenario: str = "paper",
              lanes: int | None = None) -> Summary:
    """Summaries of a batch of episodes, with early exit.

    The batch is split over all local devices (when its size divides evenly);
    on each device ``lanes`` lanes step episodes in blocks and take the
    next episode as soon as theirs has ended (early exit without idle lanes).
    Each episode's result depends on its key, its parameters and the lane
    count alone (bit for bit on one platform).

    Args:
      keys: ``[B]`` PRNG keys, one per episode.
      config: static configuration.
      params: :class:`Params` whose every leaf has a leading batch axis ``B``
        (use :func:`broadcast_params` for one shared value).
      scenario: a name in :data:`jaxherd.scenarios.SCENARIOS` or a scenario spec path (its world
        builder; the values are in ``params``: :meth:`jaxherd.scenarios.Scenario.params`).
      lanes: episodes stepped together on each device (static; None:
        :func:`default_lanes` of the default platform).

    Returns:
      A :class:`Summary` of ``[B]`` arrays.
    """
    lanes = resolve_lanes(lanes)
    local = partial(_run_local, config=config, scenario=scenario, lanes=lanes)
    devices = jax.devices()
    if len(devices) == 1 or keys.shape[0] % len(devices):
        return local(keys, params)
    mesh = Mesh(np.array(devices), ("batch",))
    sharded = jax.shard_map(local, mesh=mesh, in_specs=(P("batch"), P("batch")),
                            out_specs=P("batch"), check_vma=False)
    return sharded(keys, params)


def run_cell(scenario: str, config: Config, params: Params, episodes: int, seed: int = 0, cell: int = 0,
             chunk: int = 512, specialise: bool | None = None) -> dict:
    """Episodes ``0 .. episodes - 1`` of one sweep cell, in compiled chunks.

    Args:
      scenario: scenario name or spec path.
      config: static configuration.
      params: one design (no batch axis), shared by every episode.
      episodes: how many episodes; keys :func:`episode_key` ``(seed, cell, e)``, ``cell``
        being the sweep cell's key index (its ``key_cell``: controllers run with one
        ``cell`` meet the same episodes).
      chunk: episodes per :func:`run_batch` call (one compile for all chunks).
      specialise: run the step specialised to the cell (:func:`run_config`;
        None: as a sweep on this platform does).

    Returns:
      ``{field: np.ndarray [episodes]}`` for every :class:`Summary` field.
    """
    config = run_config(config, scenario, params.weights, specialise)
    chunk = min(chunk, episodes)
    parts = []
    for start in range(0, episodes, chunk):
        keys = episode_keys(seed, cell, np.arange(start, start + chunk))
        summary = run_batch(keys, config, broadcast_params(params, chunk), scenario)
        parts.append({k: np.asarray(v) for k, v in summary._asdict().items()})
    return {k: np.concatenate([p[k] for p in parts])[:episodes] for k in parts[0]}


def broadcast_params(params: Params, batch: int) -> Params:
    """Give every leaf of ``params`` a leading batch axis of size ``batch``."""
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + jnp.shape(x)), params)


def _lane_states(key, config: Config, params: Params, scenario: str, lanes: int | None):
    """One episode's key, parameters and initial state repeated over ``lanes`` lanes (None:
    :func:`default_lanes`)."""
    lanes = resolve_lanes(lanes)
    keys = jnp.repeat(key[None], lanes, axis=0)
    lane_params = broadcast_params(params, lanes)
    states = jax.vmap(lambda k, p: scenarios.scenario_state(scenario, k, config, p))(keys, lane_params)
    return keys, lane_params, states


@partial(jax.jit, static_argnames=("config", "scenario", "lanes"))
def reset_episode(key, config: Config, params: Params, scenario: str = "paper",
                  lanes: int | None = None) -> State:
    """The initial state of one episode, computed in :func:`run_batch`'s lane shape."""
    return jax.tree.map(lambda x: x[0], _lane_states(key, config, params, scenario, lanes)[2])


@partial(jax.jit, static_argnames=("config", "scenario", "lanes"))
def record_episode(key, config: Config, params: Params, scenario: str = "paper",
                   lanes: int | None = None):
    """One episode and its frames, computed in :func:`run_batch`'s lane shape.

    The episode fills all ``lanes`` lanes (the vmapped step shape of
    ``run_batch``; None: :func:`default_lanes`), which keeps its trajectory close to the batch one: a
    single-episode program rounds differently in the last bits, and a chaotic
    episode amplifies that. The recording loop itself is compiled apart, so
    equality with ``run_batch`` is not guaranteed to the last bit.

    Returns:
      ``(final_state, summary, frames)`` of the episode; ``frames`` is a
      :class:`jaxherd.sim.Frame` stacked over ``config.horizon`` periods.
    """
    keys, lane_params, states = _lane_states(key, config, params, scenario, lanes)
    capture_step = jax.vmap(lambda k, s, p: sim.step_frame(k, s, config, p))
    escort_step = jax.vmap(lambda k, s, p: sim.step_frame(k, s, config, p, escort_only=True))
    stages = two_queues(config)

    def body(s, _):  # the step run_batch takes: the escort-only one once the capture is over
        if stages:
            s1, frame = jax.lax.cond(s.stage[0] == CAPTURE, capture_step, escort_step, keys, s, lane_params)
        else:
            s1, frame = capture_step(keys, s, lane_params)
        return s1, jax.tree.map(lambda x: x[0], frame)

    final, frames = jax.lax.scan(body, states, None, length=config.horizon)
    final = jax.tree.map(lambda x: x[0], final)
    return final, sim.summarize(final, config), frames


class EpisodeResult(NamedTuple):
    """What :func:`simulate` returns."""

    summary: dict
    params: Params  # the run's Params, with the episode's draws (scenarios.episode_params)
    frames: sim.Frame | None
    obstacles: Obstacles


def simulate(scenario: str | scenarios.Scenario = "paper", seed: int = 0, cell: int = 0,
             episode_index: int = 0, config: Config | None = None, record: bool = False,
             specialise: bool | None = None, **overrides) -> EpisodeResult:
    """Run one episode the way ``jaxherd run`` does.

    Args:
      scenario: scenario name, spec path or :class:`jaxherd.scenarios.Scenario`;
        the parameters are its values with ``overrides`` on top
        (:meth:`jaxherd.scenarios.Scenario.resolve`, checked like the CLI's).
      seed, cell, episode_index: the episode key (:func:`episode_key`), so a
        sweep row ``(seed, key_cell, episode)`` is replayed exactly: the summary
        comes from :func:`run_batch`, bit for bit the sweep's numbers where
        the step is the sweep's (``specialise``; a specialised sweep's row is
        replayed with :func:`jaxherd.sweep.replay`).
      config: static configuration (default ``Config()``).
      record: also return the frames of every control period (from
        :func:`record_episode`, whose trajectory equals the batch one up to
        rounding in the last bits); without it the recording program is not
        compiled or run.
      specialise: run the step specialised to the episode's strategies and
        world (:func:`run_config`; None: as a sweep on this platform does).
      **overrides: parameter values by :class:`Params` field name.

    Returns:
      An :class:`EpisodeResult`: the summary as a dict of Python scalars plus
      ``outcome_name``; the :class:`Params` it ran with, the areas, R_e and
      speed fraction the episode drew in place of their ranges
      (:func:`jaxherd.scenarios.episode_params`, what the figures draw); the
      stacked :class:`jaxherd.sim.Frame` (None unless ``record``); the
      episode's obstacles (from its initial state: they do not change).

    Raises:
      ValueError: a bad override or relation (one line naming the parameter).
    """
    config = Config() if config is None else config
    resolved = scenarios.Scenario.resolve(scenario, overrides, config.dt, config)
    params = resolved.params()
    config = run_config(config, resolved.name, params.weights, specialise)
    key = episode_key(seed, cell, episode_index)
    summary = run_batch(key[None], config, broadcast_params(params, 1), resolved.name)
    start = reset_episode(key, config, params, resolved.name)
    frames = record_episode(key, config, params, resolved.name)[2] if record else None
    out = {k: v.item() for k, v in jax.tree.map(lambda x: x[0], summary)._asdict().items()}
    out["outcome_name"] = OUTCOMES[out["outcome"]]
    return EpisodeResult(out, scenarios.episode_params(params, start), frames, start.obstacles)
