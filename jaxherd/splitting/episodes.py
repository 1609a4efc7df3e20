"""Herding episodes as a splitting :class:`jaxherd.splitting.ams.System`: scores, strata, replay.

**Scores.** Each event has a per-period score whose running minimum is
``<= 0`` exactly when the episode ends by that event:

- ``breach``: the attacker's inward distance to the boundary of the containment set
  the controller declares (its :class:`jaxherd.controllers.Report`, as the world
  judges a breach: :func:`set_inner_distance`), escort stage only (+inf while
  capturing, where a breach is undefined); refused for a controller that declares
  no set (:func:`check_event`);
- ``intrusion``: the attacker's distance to the protected area's boundary;
- ``collision``: the swept agent-to-obstacle clearance less the agent radius
  (``State.min_clearance``);
- ``contact``: the swept attacker-defender gap less the agent radius
  (``State.min_gap``).

In the period that ends an episode the attacker and the set are taken at
the instant it ended (``State.event_time``), so a contact that ends the
episode before the attacker crosses the fence does not score as a breach.
The outcome decides the sign: a period that ends the episode by the event
scores ``min(value, 0)``, every other period ``max(value, 1e-6)``; the last
heading segment of an episode that ends by another outcome scores +inf
(:func:`without_last_segment`: its path is fixed at its start, so it cannot
guide a branching).

**Strata.** Without sensing noise the only randomness after the reset is the
attacker's heading segments (counter-based draws from the episode key,
:mod:`jaxherd.attackers`), which only ``paper``, ``feint`` and ``wander`` use (and
only ``wander`` while it evades). A cell is split by its drawn strategy
(weights known): those strata by splitting, the others by plain Monte-Carlo.
Under sensing noise (``Config.noise``, ``sense_sigma > 0``) every period draws
the controller's measurement error from the key (:func:`jaxherd.mismatch.sensing_noise`),
so every stratum is split.

**Branching** happens at the first branch point at or after the period the
survivor's score crossed the level (:mod:`jaxherd.splitting.ams`: between two
draws a clone would repeat its parent): a heading-segment boundary, or under
sensing noise every period. Each particle's state
at its last branching is kept, and the survivor is re-run from there to the
branch period (``resim_env_steps`` counts what re-simulating every clone
from its root would have cost instead).
"""

from __future__ import annotations

import dataclasses
import json
from functools import partial
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxherd import batch, controllers, geometry, numerics, scenarios, sim
from jaxherd.splitting import ams
from jaxherd.types import (
    BREACH,
    CAPTURE,
    COLLISION,
    CONTACT,
    ESCORT,
    INTRUSION,
    OUTCOMES,
    STRATEGIES,
    SUCCESS,
    TIMEOUT,
    WEIGHT_PARAMS,
    Config,
    Params,
    State,
    strategy_weights,
)
from jaxherd.validate import ConfigError

EVENTS = {"breach": BREACH, "intrusion": INTRUSION, "collision": COLLISION, "contact": CONTACT}
"""The events splitting estimates, by name: their outcome codes."""

SPLITTABLE = ("paper", "feint", "wander")
"""The strategies with randomness after the reset without sensing noise (their heading
segments; ``wander``'s also while it evades). Under sensing noise every strategy has some."""

QUEUE = 32
"""The samples a lane takes at most in one call of :meth:`LatentEpisodes.evaluate`'s program (its
capacity is ``QUEUE * lanes``; more samples take more calls)."""

TINY = 1e-6
"""The least score of a period that does not end the episode by the event [m]."""


def _rows(mask, a):
    return mask.reshape(mask.shape + (1,) * (a.ndim - mask.ndim))


OTHERS = ("keep", "inf")
"""How a latent sample that ends by another failure (an outcome other than the event, success and
timeout: it can no longer reach the event) scores: ``keep``, its running minimum, or ``inf``, outside
every level (:class:`LatentEpisodes`; subset simulation's score is a function of the whole episode,
so it need not be a running minimum, only ``<= 0`` exactly at the event)."""

def check_others(others: str) -> None:
    """Refuse an ``others`` not in :data:`OTHERS`.

    Raises:
      ConfigError: one line.
    """
    if others not in OTHERS:
        raise ConfigError(f"others: must be one of {', '.join(OTHERS)}, got {others!r}")


SCORES = ("distance", "judgment")
"""Breach scores: the inward distance alone, or the judgment function's running minimum
above 0 plus the inward distance (:func:`period_score`)."""


def period_score(event: str, s0: State, s1: State, report, config: Config, params: Params,
                 score: str = "distance"):
    """The score of the period from ``s0`` to ``s1`` (one episode) for ``event`` (static).

    ``report`` is the controller's :class:`jaxherd.controllers.Report` of the
    period (breach reads its containment set). ``score`` (static, breach only):
    ``"distance"``, the inward distance; ``"judgment"``, ``max(State.min_J, 0)``
    plus the inward distance, which orders paths by the reach-avoid game (J > 0:
    the defender wins its edge, Theorem 1) until some J is negative, and by the
    distance from there.
    """
    dtype = s1.x_A.dtype
    ended = s0.alive & ~s1.alive
    t0 = s0.step.astype(dtype) * config.dt
    frac = jnp.where(ended, jnp.clip((s1.event_time - t0) / config.dt, 0.0, 1.0), 1.0)
    x_A = s0.x_A + frac * (s1.x_A - s0.x_A)
    if event == "breach":
        inside = set_inner_distance(x_A, report, frac, config)
        if score == "judgment":
            inside = inside + jnp.maximum(s1.min_J, 0.0)
        value = jnp.where(s1.stage == ESCORT, inside, jnp.inf)
    elif event == "intrusion":
        value = numerics.safe_norm(x_A - s1.x_P) - s1.r_P
    elif event == "collision":
        value = s1.min_clearance - params.agent_radius
    else:
        value = s1.min_gap - params.agent_radius
    return jnp.where(s1.outcome == EVENTS[event], jnp.minimum(value, 0.0), jnp.maximum(value, TINY))


def set_inner_distance(x_A, report, frac, config: Config):
    """The attacker at ``x_A``'s inward distance to the boundary of the containment set the
    controller declared for the period (``report``, a :class:`jaxherd.controllers.Report`),
    the set at fraction ``frac`` of the period (negative outside).

    The breach score's only reading of the set: its vertices at ``frac`` are
    ``set_centre + frac * dt * set_velocity + set_offsets``, its outward normals
    ``set_normals``, the polygon the world judges a breach against
    (:func:`jaxherd.sim.step_frame`).
    """
    vertices = report.set_centre + (frac * config.dt) * report.set_velocity + report.set_offsets
    return geometry.polygon_inner_distance(x_A, vertices, report.set_normals)


def check_event(event: str, config: Config) -> None:
    """Refuse ``event`` where ``config``'s controller cannot have it scored.

    Raises:
      ConfigError: breach with a controller that declares no containment set (one line).
    """
    controller = controllers.get(config.controller)
    if event == "breach" and "set" not in controller.declares:
        raise ConfigError(f"event: breach needs a controller that declares a containment set; "
                          f"{config.controller!r} declares none (intrusion, collision and contact "
                          f"work with any controller)")


def check_event_and_score(event: str, score: str, config: Config) -> None:
    """Refuse an unknown event, a score it cannot take, or a breach without a declared set (one line).

    Raises:
      ConfigError: naming the setting.
    """
    if event not in EVENTS:
        raise ConfigError(f"event: must be one of {', '.join(EVENTS)}, got {event!r}")
    if score not in SCORES or (score != "distance" and event != "breach"):
        raise ConfigError(f"score: must be one of {', '.join(SCORES)} (judgment: breach only), "
                          f"got {score!r} for {event}")
    check_event(event, config)


def _active(s: State, capture_only: bool):
    """``[n]``: the lanes a period steps: those alive (and still capturing where ``capture_only``)."""
    return s.alive & (s.stage == CAPTURE) if capture_only else s.alive


def _period(keys, s: State, config: Config, params: Params, escort_only: bool, capture_only: bool):
    """One period of ``n`` lanes as the splitting programs step them: the :func:`_active` lanes take
    the step (its escort-only form where ``escort_only``), the others keep their state.

    Returns:
      ``(active [n], s1, frame)``.
    """
    active = _active(s, capture_only)
    step = jax.vmap(lambda k, x: sim.step_frame(k, x, config, params, escort_only=escort_only))
    stepped, frame = step(keys, s)
    return active, jax.tree.map(lambda a, b: jnp.where(_rows(active, a), a, b), stepped, s), frame


@partial(jax.jit, static_argnames=("config", "event", "score", "whole"))
def extend_lanes(states: State, keys, cut, new_keys, params: Params, config: Config, event: str,
                 score: str = "distance", whole: bool = False):
    """:meth:`jaxherd.splitting.ams.System.extend` of episodes on ``n`` lanes (``params`` shared).

    As :func:`jaxherd.batch.run_batch` steps an episode: the whole step while
    its capture stage lasts (lanes already escorting wait), then the
    escort-only step, so which step a period gets is a property of the
    episode, not of the lanes beside it; a controller without ``act_escort``
    takes the whole step throughout.

    A period's state is a branch point (``fresh``) where the attacker's
    heading segment has run out (the next escort period draws the next one
    from the key) or the episode has ended, and under sensing noise
    (``config.noise``, ``params.sense_sigma > 0``) every period (the next one
    measures new noise from the key).

    ``whole`` (static) keeps the path as scored to the episode's end (subset
    simulation's score, :class:`LatentEpisodes`); else its last segment is
    masked (:func:`without_last_segment`).

    Returns:
      ``(branch, path [n, horizon], steps [n], final, fresh [n, horizon])``.
    """
    n, horizon = keys.shape[0], config.horizon
    path0 = jnp.full((n, horizon), jnp.inf, states.x_A.dtype)
    fresh0 = jnp.zeros((n, horizon), bool)
    lanes = jnp.arange(n)
    every = (params.sense_sigma > 0) if config.noise else False  # every period a branch point

    vscore = jax.vmap(lambda a, b, r: period_score(event, a, b, r, config, params, score))

    def phase(carry, escort_only: bool, capture_only: bool):
        def one(_, c):
            s, saved, path, fresh, steps = c
            k = jnp.where((s.step < cut)[:, None], keys, new_keys)
            active, s1, frame = _period(k, s, config, params, escort_only, capture_only)
            at = (lanes, jnp.where(active, s.step, horizon))
            path = path.at[at].set(vscore(s, s1, frame.report), mode="drop")
            fresh = fresh.at[at].set((s1.att_timer <= 0) | ~s1.alive | every, mode="drop")
            hit = active & (s1.step == cut)
            saved = jax.tree.map(lambda a, b: jnp.where(_rows(hit, a), a, b), s1, saved)
            return s1, saved, path, fresh, steps + active.astype(jnp.int32)

        return jax.lax.while_loop(lambda c: jnp.any(_active(c[0], capture_only)),
                                  lambda c: jax.lax.fori_loop(0, batch.BLOCK, one, c), carry)

    carry = (states, states, path0, fresh0, jnp.zeros(n, jnp.int32))
    if not batch.two_queues(config):  # one queue, the whole step
        final, saved, path, fresh, steps = phase(carry, False, False)
    else:
        final, saved, path, fresh, steps = phase(phase(carry, False, True), True, False)
    if not whole:
        path = without_last_segment(path, fresh, states.step, final, event)
    return saved, path, steps, final, fresh


def without_last_segment(path, fresh, start, final: State, event: str):
    """``path [n, horizon]`` with +inf over the last segment of every episode that ended
    by an outcome other than ``event`` (static): the periods after its last branch point
    (``fresh [n, horizon]``) before its end, or after ``start [n]`` (the period the
    lanes started from, a branch point) where it has none in between.

    Such a segment's path is fixed at its start (no draw inside it), so its
    values cannot guide a branching (a clone branched in it would repeat it);
    scoring it +inf keeps the running score a function of the chain observed at
    its branch points, and the event still the running score ``<= 0``.
    """
    t = jnp.arange(path.shape[1])[None]
    end = final.step[:, None]
    inner = fresh & (t >= start[:, None]) & (t < end - 1)
    seg = jnp.max(jnp.where(inner, t + 1, start[:, None]), axis=1, keepdims=True)
    other = (~final.alive & (final.outcome != EVENTS[event]))[:, None]
    return jnp.where(other & (t >= seg) & (t < end), jnp.inf, path)


class Episodes:
    """One cell's episodes (one strategy stratum or the whole cell) as a splitting system.

    Root particle ``i`` is episode ``i`` of the cell: key
    :func:`jaxherd.batch.episode_key` ``(seed, cell, i)``.
    """

    def __init__(self, scenario: str, config: Config, params: Params, event: str, seed: int = 0,
                 cell: int = 0, lanes: int | None = None, score: str = "distance"):
        check_event_and_score(event, score, config)
        config = batch.with_drawn_strategies(config, params.weights)  # wander, where drawn
        self.scenario, self.config, self.params, self.event = scenario, config, params, event
        self.seed, self.cell, self.score = seed, cell, score
        self.lanes = batch.resolve_lanes(lanes)
        self.horizon = config.horizon

    def roots(self, ids):
        keys = batch.episode_keys(self.seed, self.cell, np.asarray(ids))
        states = _reset(keys, self.config, self.params, self.scenario)
        return jax.tree.map(np.asarray, states), np.asarray(jax.random.key_data(keys))

    def extend(self, states, keys, cut, new_keys) -> ams.Extension:
        def run(states, keys, cut, new_keys):
            return extend_lanes(states, keys, cut, new_keys, self.params, self.config, self.event, self.score)
        return ams.in_lanes(run, self.lanes, states, keys, cut, new_keys)


@partial(jax.jit, static_argnames=("config", "scenario"))
def _reset(keys, config: Config, params: Params, scenario: str) -> State:
    return jax.vmap(lambda k: scenarios.scenario_state(scenario, k, config, params))(keys)


class Stratum(NamedTuple):
    """One drawn strategy of a cell."""

    strategy: str
    weight: float  # its normalised weight in the cell
    method: str  # "splitting" or "monte_carlo"


def noisy(config: Config, params: Params) -> bool:
    """Whether the cell's controller measures sensing noise (``config.noise`` and ``sense_sigma > 0``):
    then every period draws from the key and every stratum can be split."""
    return bool(config.noise and float(params.sense_sigma) > 0)


def strata(params: Params, config: Config | None = None) -> list[Stratum]:
    """The strata of a cell: each strategy of positive weight, split where it can be
    (every one under sensing noise, :func:`noisy`; ``config`` None: noiseless).

    Raises:
      ConfigError: no stratum has randomness after the reset (one line).
    """
    w = np.asarray(params.weights, np.float64)
    w = w / w.sum()
    every = config is not None and noisy(config, params)
    out = [Stratum(name, float(w[i]), "splitting" if every or name in SPLITTABLE else "monte_carlo")
           for i, name in enumerate(STRATEGIES) if w[i] > 0]
    if not any(s.method == "splitting" for s in out):
        raise ConfigError(f"strategy: no stratum can be split (only {', '.join(SPLITTABLE)} draw anything "
                          f"after the reset without sensing noise, --noise with sense_sigma > 0; this cell "
                          f"draws {', '.join(s.strategy for s in out)})")
    return out


LATENT_DRAWS = 540
"""Heading-segment draws a :class:`LatentEpisodes` takes from z where the config sets
none: 180 segments, a 200 s escort at the mean hold and more (docs/rare.md, "Episodes as
functions of z": the longest of the curve's episodes measured drew 157)."""

RESET_DRAWS = ("escape_range", "speed_fraction", "heading_0", "heading_1")
"""The reset's continuous attacker draws z holds after the segment draws, in this order."""

NOISE_BLOCK_SECONDS = 1.0
"""The length of a sensing-noise block a :class:`LatentEpisodes` moves by one coordinate of
z where the config sets none [s] (``Config.latent_noise_period`` = this over dt, rounded)."""

HEADING_STRATEGIES = ("dash", "feint")
"""The strategies that steer by the reset's headings."""


def latent_moves(strategy: str, params: Params, config: Config | None = None) -> tuple[str, ...]:
    """What a latent vector moves in a stratum of ``strategy``: ``"segments"``
    (:data:`SPLITTABLE`), ``"headings"`` (:data:`HEADING_STRATEGIES`), ``"noise"`` under
    sensing noise (:func:`noisy`; ``config`` None: noiseless), and ``"escape_range"``,
    ``"speed_fraction"`` where that range has a width (``params``)."""
    moves = ("segments",) * (strategy in SPLITTABLE) + ("headings",) * (strategy in HEADING_STRATEGIES)
    moves += ("noise",) * (config is not None and noisy(config, params))
    for name, value in (("escape_range", params.R_e), ("speed_fraction", params.att_speed)):
        value = np.asarray(value)
        if value.ndim and value[1] > value[0]:
            moves += (name,)
    return moves


def latent_strata(params: Params, config: Config | None = None) -> list[Stratum]:
    """The strata of a cell for subset simulation: each strategy of positive weight,
    ``"subset"`` where a latent vector moves its episodes (:func:`latent_moves`: every
    one under sensing noise), ``"monte_carlo"`` where it moves nothing (``config`` None:
    noiseless).

    Raises:
      ConfigError: z moves no stratum of the cell (one line).
    """
    w = np.asarray(params.weights, np.float64)
    w = w / w.sum()
    out = [Stratum(name, float(w[i]), "subset" if latent_moves(name, params, config) else "monte_carlo")
           for i, name in enumerate(STRATEGIES) if w[i] > 0]
    if not any(s.method == "subset" for s in out):
        raise ConfigError(f"strategy: z moves no stratum (heading draws: {', '.join(SPLITTABLE)}; reset "
                          f"headings: {', '.join(HEADING_STRATEGIES)}; every strategy: R_e or att_speed as "
                          f"a range [lo, hi], or sensing noise); this cell draws "
                          f"{', '.join(s.strategy for s in out)} with R_e and att_speed fixed, no noise")
    return out


class LatentEpisodes:
    """One stratum's episodes as functions of a standard-normal latent vector z: a
    :class:`jaxherd.splitting.subset.LatentSystem` (subset simulation).

    Sample ``(key, z)`` is the episode of key ``key`` (root sample ``i``:
    :func:`jaxherd.batch.episode_key` ``(seed, cell, i)``) with its uniform draws
    ``Phi(z)`` (the normal CDF) in place of the key's: ``z[:draws]`` the first
    ``draws`` heading-segment draws (``Config.latent_draws``: 3 a segment, hold
    time, vertex choice, angle; past them the hash of the key), then the reset's
    R_e, speed fraction and the two headings (:data:`RESET_DRAWS`), then under
    sensing noise (:func:`noisy`) one coordinate a block of
    ``Config.latent_noise_period`` periods (:func:`noise_blocks`): the noise of
    block ``b`` is drawn from the key and the float32 bits of its coordinate
    (:func:`jaxherd.mismatch.noise_key`), so a new value redraws that block's
    noise. Whatever else the key drives (the world's layout unless
    ``layout_in_z``, the area radii, the segment draws past ``draws``, the
    noise past the blocks) is fixed along a chain (but for key moves:
    :mod:`jaxherd.splitting.subset`). The score of a sample is the running minimum of
    :func:`period_score` over the whole episode, and its ``first_use`` the
    period each coordinate of z is first read at (a segment's three: the period
    that drew it, ``State.latent_at``, inf where none did; the reset's: 0; a
    noise block's: its first period, :func:`noise_first_use`), which subset
    simulation's local moves cut at, and its ``closest`` the first period at
    which the running minimum was reached. :meth:`evaluate` runs the samples
    through a lane queue (:meth:`queued`), :meth:`run` (replays) in chunks of
    ``lanes`` with the whole path: the same bits where ``lanes`` is a multiple of
    the CPU's vector width (16 covers AVX2 and AVX-512); at another lane count a
    sample in the vector loop's remainder lanes rounds otherwise, so its bits
    depend on where it ran. ``noise_in_z`` False draws the
    noise from the key alone, fixed along a chain (the system before the noise
    blocks: it replays the failures of runs from then, :func:`replay`). ``noise_law``
    (``Config.latent_noise_law``; None: ``config``'s): ``"hash"``, a new value of a block's coordinate
    draws its noise anew; ``"rotation"``, the block's noise turns with it, so a
    small move of z is a small change of the noise; ``"normal"``, blocks of one period
    whose ``2 (N + 1)`` coordinates are the period's noise itself (:func:`noise_width`,
    :func:`jaxherd.mismatch.sensing_noise`).
    ``layout_in_z`` (None: ``Config.latent_layout``; the paper world only) appends the
    obstacles' layout draws (:data:`jaxherd.scenarios.PAPER_LAYOUT_DRAWS`, from ``Phi(z)``:
    the jitters, then the phases, first read at 0) in place of the key's, so a chain moves
    the layout too.

    Raises:
      ConfigError: an unknown event or score, a stratum z moves nothing in, or the layout
        in z of a world other than the paper's (one line).
    """

    def __init__(self, scenario: str, config: Config, params: Params, event: str, seed: int = 0,
                 cell: int = 0, lanes: int | None = None, score: str = "distance", noise_in_z: bool = True,
                 noise_law: str | None = None, layout_in_z: bool | None = None, others: str = "keep"):
        check_event_and_score(event, score, config)
        check_others(others)
        drawn = latent_strata(params, config)  # raises where z moves nothing
        if len(drawn) != 1:
            raise ConfigError(f"strategy: a latent system is one stratum; this cell draws "
                              f"{', '.join(s.strategy for s in drawn)} (episodes.stratum_params)")
        law = noise_law or config.latent_noise_law
        layout_in_z = config.latent_layout if layout_in_z is None else layout_in_z
        blocks, period = noise_blocks(config, params, law) if noise_in_z else (0, config.latent_noise_period)
        config = dataclasses.replace(config, latent_draws=config.latent_draws or LATENT_DRAWS,
                                     latent_noise_blocks=blocks, latent_noise_period=period,
                                     latent_noise_law=law if blocks else "hash", latent_layout=layout_in_z)
        config = batch.with_drawn_strategies(config, params.weights)
        check_layout(scenario, layout_in_z)
        self.layout = scenarios.PAPER_LAYOUT_DRAWS if layout_in_z else 0
        self.scenario, self.config, self.params, self.event = scenario, config, params, event
        self.seed, self.cell, self.score, self.others = seed, cell, score, others
        self.lanes = batch.resolve_lanes(lanes)
        self.horizon = config.horizon
        self.draws = config.latent_draws
        self.dim = self.draws + len(RESET_DRAWS) + blocks * noise_width(config) + self.layout

    def keys(self, ids) -> np.ndarray:
        return np.asarray(jax.random.key_data(batch.episode_keys(self.seed, self.cell, np.asarray(ids))),
                          np.uint32)

    def _samples(self, keys, z):
        """``(keys [n, 2] uint32, z [n, dim] float64)``, checked.

        Raises:
          ValueError: other shapes.
        """
        keys, z = np.asarray(keys, np.uint32), np.asarray(z, np.float64)
        if keys.shape != (len(keys), 2) or z.shape != (len(keys), self.dim):
            raise ValueError(f"keys must be [n, 2] and z [n, {self.dim}], got {keys.shape} and {z.shape}")
        return keys, z

    def run(self, keys, z) -> ams.Extension:
        """The samples' whole episodes (:func:`extend_lanes`'s, ``whole``), in chunks of ``lanes``
        (the last padded by repeating its first sample)."""
        keys, z = self._samples(keys, z)
        parts = []
        for lo in range(0, len(keys), self.lanes):
            idx = np.arange(lo, lo + self.lanes)
            idx = np.where(idx < len(keys), idx, lo)
            out = _latent_run(jnp.asarray(keys[idx]), jnp.asarray(z[idx], self.params.V_A.dtype), self.params,
                              self.config, self.scenario, self.event, self.score)
            m = min(self.lanes, len(keys) - lo)
            parts.append(jax.tree.map(lambda a, m=m: np.asarray(a)[:m], out))
        return ams.Extension(*jax.tree.map(lambda *a: np.concatenate(a), *parts))

    def queued(self, keys, z) -> Queued:
        """The samples' whole episodes as :meth:`run` steps them, kept as :class:`Queued` (NumPy
        ``[n]``), on lanes fed from a queue (:func:`_latent_queue`, :data:`QUEUE` samples a lane
        at most per call: one program whatever ``n``)."""
        keys, z = self._samples(keys, z)
        capacity, parts = QUEUE * self.lanes, []
        for lo in range(0, len(keys), capacity):
            m = min(capacity, len(keys) - lo)
            idx = lo + np.minimum(np.arange(capacity), m - 1)  # rows past m are never run
            out = _latent_queue(jnp.asarray(keys[idx]), jnp.asarray(z[idx], self.params.V_A.dtype), m,
                                self.params, self.config, self.scenario, self.event, self.score, self.lanes)
            parts.append(jax.tree.map(lambda a, m=m: np.asarray(a)[:m], out))
        return Queued(*jax.tree.map(lambda *a: np.concatenate(a), *parts))

    def evaluate(self, keys, z):
        from jaxherd.splitting.subset import Evaluation

        ep = self.queued(keys, z)
        drawn = np.asarray(ep.latent_at)
        parts = [np.repeat(np.where(drawn >= 0, drawn, np.inf), 3, axis=1)[:, :self.draws],
                 np.zeros((len(drawn), len(RESET_DRAWS))), noise_first_use(self.config, ep.steps),
                 np.zeros((len(drawn), self.layout))]
        score, outcome = ep.score.astype(np.float64), np.asarray(ep.outcome, np.int32)
        if self.others == "inf":
            score = np.where(np.isin(outcome, (SUCCESS, TIMEOUT, EVENTS[self.event])), score, np.inf)
        return Evaluation(score=score, env_steps=ep.steps.astype(np.int64), outcome=outcome,
                          first_use=np.concatenate(parts, axis=1), closest=ep.closest.astype(np.int64))


def check_layout(scenario: str, layout_in_z: bool) -> None:
    """Refuse the layout in z (``Config.latent_layout``) for a world other than the paper's.

    Raises:
      ConfigError: one line.
    """
    world = scenarios.Scenario.load(scenario).world
    if layout_in_z and world != "paper":
        raise ConfigError(f"latent_layout: only the paper world's layout can be drawn from z, "
                          f"not {world!r}'s")


def noise_blocks(config: Config, params: Params, law: str = "hash") -> tuple[int, int]:
    """``(blocks, period)``: the sensing-noise blocks a :class:`LatentEpisodes` of ``config``
    moves by z and their length in periods: ``config``'s where it sets blocks, none
    without sensing noise (:func:`noisy`), else blocks of :data:`NOISE_BLOCK_SECONDS`
    covering the horizon (``law`` ``"normal"``: of one period)."""
    if config.latent_noise_blocks:
        return config.latent_noise_blocks, config.latent_noise_period
    if not noisy(config, params):
        return 0, config.latent_noise_period
    period = 1 if law == "normal" else max(1, round(NOISE_BLOCK_SECONDS / config.dt))
    return -(-config.horizon // period), period


def noise_width(config: Config) -> int:
    """The coordinates of z a noise block holds: ``2 (N + 1)`` normals under ``"normal"``, else one."""
    return 2 * (config.N + 1) if config.latent_noise_law == "normal" else 1


def noise_first_use(config: Config, steps) -> np.ndarray:
    """``[n, latent_noise_blocks * noise_width]`` float64: the period at which each sample's episode
    (``steps [n]`` periods long) first reads each noise block's coordinates of z (:func:`noise_width`),
    block ``b`` at period ``b * latent_noise_period``; ``np.inf`` for a block past its end."""
    start = np.arange(config.latent_noise_blocks, dtype=np.float64) * config.latent_noise_period
    first = np.where(start[None] < np.asarray(steps)[:, None], start[None], np.inf)
    return np.repeat(first, noise_width(config), axis=1)


def latent_state(state: State, z, config: Config, params: Params) -> State:
    """``state`` (one episode at reset) with its draws from the latent vector ``z``
    (:class:`LatentEpisodes`): ``State.latent`` and the attacker's traits from ``Phi(z)``,
    the noise blocks' coordinates (``Mismatch.latent``) the next ones, as float32."""
    u = jax.scipy.special.ndtr(z)
    draws = config.latent_draws
    if config.latent_noise_blocks:
        start, blocks = draws + len(RESET_DRAWS), config.latent_noise_blocks
        noise = z[start:start + blocks * noise_width(config)].astype(jnp.float32)
        if config.latent_noise_law == "normal":
            noise = noise.reshape(blocks, config.N + 1, 2)
        state = state._replace(mism=state.mism._replace(latent=noise))
    return state._replace(
        latent=u[:draws].astype(jnp.float32),
        escape_range=numerics.from_range(u[draws], params.R_e),
        speed_fraction=numerics.from_range(u[draws + 1], params.att_speed),
        headings=2 * jnp.pi * u[draws + 2:draws + 4])


def _latent_resets(keys, z, params: Params, config: Config, scenario: str) -> State:
    """The reset states of the samples ``(keys [n, 2], z [n, dim])`` (:func:`latent_state`; under
    ``config.latent_layout`` the paper world's obstacles from z's last coordinates)."""
    def reset(k, x):
        if config.latent_layout:
            layout = jax.scipy.special.ndtr(x[-scenarios.PAPER_LAYOUT_DRAWS:])
            world = scenarios.paper_state(k, config, params, layout)
        else:
            world = scenarios.scenario_state(scenario, k, config, params)
        return latent_state(world, x, config, params)
    return jax.vmap(reset)(jax.random.wrap_key_data(keys), z)


@partial(jax.jit, static_argnames=("config", "scenario", "event", "score"))
def _latent_run(keys, z, params: Params, config: Config, scenario: str, event: str, score: str):
    states = _latent_resets(keys, z, params, config, scenario)
    return extend_lanes(states, keys, jnp.full(keys.shape[0], config.horizon, jnp.int32), keys, params,
                        config, event, score, whole=True)


class Queued(NamedTuple):
    """What :func:`_latent_queue` keeps of each sample's whole episode."""

    score: jax.Array  # [C] the running minimum of period_score over the episode
    closest: jax.Array  # [C] the first period at which it was reached
    steps: jax.Array  # [C] the periods the episode lasted
    outcome: jax.Array  # [C]
    latent_at: jax.Array  # [C, segments] State.latent_at at the end


@partial(jax.jit, static_argnames=("config", "scenario", "event", "score", "lanes"))
def _latent_queue(keys, z, count, params: Params, config: Config, scenario: str, event: str, score: str,
                  lanes: int) -> Queued:
    """Samples ``0 .. count - 1`` (traced) of ``keys [C, 2]`` and ``z [C, dim]`` to their ends, as
    :func:`_latent_run` steps each (the whole step while it captures, then the escort-only one; the
    same period scores, kept as their running minimum and its first period instead of a path), on
    ``lanes`` lanes fed from a queue (:func:`jaxherd.batch._drain`): a lane whose episode has ended
    takes the next sample, where :func:`_latent_run`'s lanes wait for the longest episode of theirs.
    Rows from ``count`` on are zero."""
    capacity = keys.shape[0]
    vscore = jax.vmap(lambda a, b, r: period_score(event, a, b, r, config, params, score))

    def start(ep):
        s = _latent_resets(keys[ep], z[ep], params, config, scenario)
        return keys[ep], s, jnp.full(ep.shape, jnp.inf, s.x_A.dtype), jnp.zeros(ep.shape, jnp.int32)

    def blocks(escort_only: bool, capture_only: bool):
        def one(_, lane):
            k, s, best, at = lane
            active, s1, frame = _period(k, s, config, params, escort_only, capture_only)
            value = vscore(s, s1, frame.report)
            lower = active & (value < best)  # strictly: the first period of the minimum
            return k, s1, jnp.where(lower, value, best), jnp.where(lower, s.step, at)
        return lambda lane: jax.lax.fori_loop(0, batch.BLOCK, one, lane)

    def ended(lane):
        return ~lane[1].alive

    def kept(lane):
        _, s, best, at = lane
        return Queued(best, at, s.step, s.outcome, s.latent_at)

    if not batch.two_queues(config):
        return batch._drain(start, blocks(False, False), ended, kept, capacity, lanes, count)
    escorting = batch._drain(start, blocks(False, True), lambda lane: ended(lane) | (lane[1].stage == ESCORT),
                             lambda lane: lane, capacity, lanes, count)
    return batch._drain(lambda ep: jax.tree.map(lambda x: x[ep], escorting), blocks(True, False), ended, kept,
                        capacity, lanes, count)


def stratum_params(params: Params, strategy: str) -> Params:
    """``params`` with every episode drawing ``strategy`` (the stratum's conditional law:
    the strategy's uniform draw is independent of every other reset draw)."""
    weights = strategy_weights(strategy)
    return params._replace(weights=jnp.asarray([weights[w] for w in WEIGHT_PARAMS], params.weights.dtype))


def monte_carlo(scenario: str, config: Config, params: Params, event: str, episodes: int, seed: int = 0,
                cell: int = 0) -> dict:
    """Plain Monte-Carlo of ``event``: ``{p_hat, p_low, p_high (Wilson 95 %), hits, episodes, env_steps}``."""
    from jaxherd.stats import wilson_interval

    out = batch.run_cell(scenario, config, params, episodes, seed=seed, cell=cell,
                         chunk=min(episodes, 4096))
    hits = int(np.sum(out["outcome"] == EVENTS[event]))
    low, high = wilson_interval(hits, episodes)
    return dict(p_hat=hits / episodes, p_low=float(low), p_high=float(high), hits=hits, episodes=episodes,
                env_steps=int(np.sum(out["steps"])))


def replay_keys(root_key, branches, horizon: int) -> np.ndarray:
    """``[horizon, 2]``: the key words a particle steps with at each period (the root
    key, then from each branching ``(period, key)`` on its key)."""
    keys = np.broadcast_to(np.asarray(root_key, np.uint32), (horizon, 2)).copy()
    for period, key in branches:
        keys[period:] = np.asarray(key, np.uint32)
    return keys


def replay_state(system: ams.System, root: int, branches) -> ams.Extension:
    """A particle re-simulated from its root along its branchings by the splitting
    program itself (so with the bits of the run that found it).

    Returns:
      Its :class:`jaxherd.splitting.ams.Extension` over the whole path (``final``:
      its end state; ``steps``: the periods it lasted; ``branch``: the state
      at its last branching).
    """
    states, key = system.roots(np.array([root]))
    t = np.arange(system.horizon)
    path, start = np.full((1, system.horizon), np.inf), 0
    for period, new in [*branches, (system.horizon, None)]:
        new = key if new is None else np.array([new], np.uint32)
        ext = system.extend(states, key, np.array([period], np.int32), new)
        path = np.where(t < start, path, ext.path)  # the stored state's period is where its stretch starts
        start, states, key = period, ext.branch, new
    return ams.Extension(ext.branch, path, np.asarray(ext.final.step), ext.final, ext.fresh)


@partial(jax.jit, static_argnames=("config", "scenario", "lanes"))
def _record(key0, key_schedule, config: Config, params: Params, scenario: str, lanes: int):
    state = scenarios.scenario_state(scenario, jax.random.wrap_key_data(key0), config, params)
    return _recording(state, key_schedule, config, params, lanes)


@partial(jax.jit, static_argnames=("config", "scenario", "lanes"))
def _record_latent(key0, z, config: Config, params: Params, scenario: str, lanes: int):
    state = scenarios.scenario_state(scenario, jax.random.wrap_key_data(key0), config, params)
    schedule = jnp.broadcast_to(key0, (config.horizon, 2))
    return _recording(latent_state(state, z, config, params), schedule, config, params, lanes)


def _recording(state: State, key_schedule, config: Config, params: Params, lanes: int):
    states = jax.tree.map(lambda x: jnp.broadcast_to(x, (lanes,) + x.shape), state)
    capture_step = jax.vmap(lambda k, s: sim.step_frame(k, s, config, params), in_axes=(None, 0))
    escort_step = jax.vmap(lambda k, s: sim.step_frame(k, s, config, params, escort_only=True),
                           in_axes=(None, 0))

    stages = batch.two_queues(config)

    def body(s, k):
        if stages:
            s1, frame = jax.lax.cond(s.stage[0] == CAPTURE, capture_step, escort_step, k, s)
        else:
            s1, frame = capture_step(k, s)
        return s1, jax.tree.map(lambda x: x[0], frame)

    final, frames = jax.lax.scan(body, states, key_schedule)
    return jax.tree.map(lambda x: x[0], final), frames


def replay_sample(system: LatentEpisodes, key, z):
    """Replay the sample ``(key, z)`` of a latent system: :func:`replay`'s result for it.

    The final state and summary come from :meth:`LatentEpisodes.run` (the
    sample's bits, ``summary["score"]`` its score); the frames from a recording
    of the same episode, equal to it up to rounding in the last bits.

    Returns:
      ``(result, config)``, as :func:`replay`.
    """
    key, z = np.asarray(key, np.uint32).reshape(2), np.asarray(z, np.float64).reshape(system.dim)
    ext = system.run(key[None], z[None])
    config, params = system.config, system.params
    final, frames = _record_latent(jnp.asarray(key), jnp.asarray(z, params.V_A.dtype), config, params,
                                   system.scenario, system.lanes)
    return _replayed(ext, final, frames, config, params), config


def _replayed(ext, final, frames, config: Config, params: Params) -> batch.EpisodeResult:
    """A replay's result: the estimator's own program's summary (``ext``, exact) with its score,
    and the recording's frames and outcome (``final``, ``frames``)."""
    exact_final = jax.tree.map(lambda a: jnp.asarray(a[0]), ext.final)
    summary = {k: v.item() for k, v in sim.summarize(exact_final, config)._asdict().items()}
    summary["outcome_name"] = OUTCOMES[summary["outcome"]]
    summary["recorded_outcome"] = OUTCOMES[int(final.outcome)]
    summary["score"] = float(np.min(ext.path))
    return batch.EpisodeResult(summary, scenarios.episode_params(params, final), frames, final.obstacles)


def load_failures(path) -> dict:
    """A ``failures.json`` written by :func:`jaxherd.splitting.run.rare`.

    Raises:
      ConfigError: not such a file (one line).
    """
    try:
        data = json.loads(Path(path).read_text())
        data["particles"], data["run"]  # noqa: B018
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ConfigError(f"--replay: {path}: not a failures.json of jaxherd rare ({err})") from None
    return data


def _run_cell(run: dict):
    """``(config, resolved scenario)`` of a rare run's identity (``run.json``; a
    ``failures.json``'s ``run``)."""
    config = Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in run["config"].items()})
    return config, scenarios.Scenario.resolve(run["scenario"], run["overrides"], config.dt, config)


def latent_system(run: dict, strategy: str) -> LatentEpisodes:
    """The :class:`LatentEpisodes` of stratum ``strategy`` of a subset-simulation run, from its
    identity (``run.json``; a ``failures.json``'s ``run``): its scenario, overrides, config, event,
    seed, cell, lanes and score, the noise in z where the run marks it or its config has blocks
    (the runs from before the noise blocks draw it from the key)."""
    config, resolved = _run_cell(run)
    noise_in_z = run.get("noise") == "latent" or config.latent_noise_blocks > 0
    return LatentEpisodes(resolved.name, config, stratum_params(resolved.params(), strategy), run["event"],
                          run["seed"], run["cell"], run["lanes"], run.get("score", "distance"), noise_in_z,
                          others=run.get("others", "keep"))


def replay(path, index: int = 0):
    """Replay failing particle ``index`` of a ``failures.json``: its frames, for the figures
    (a subset simulation's, ``run["method"] == "subset"``: :func:`replay_sample`).

    The final state and summary come from the splitting program itself (the
    particle's bits); the frames from a recording of the same key schedule,
    whose trajectory equals it up to rounding in the last bits (as
    :func:`jaxherd.batch.record_episode`'s does a batch's).

    Returns:
      ``(result, config)``: a :class:`jaxherd.batch.EpisodeResult` (its summary
      has ``outcome_name`` and ``recorded_outcome``, the recording's) and the
      :class:`Config`, what :func:`jaxherd.figures.paper_figures` and
      :func:`jaxherd.figures.plot_trajectory` take.

    Raises:
      ConfigError: a bad file or index (one line).
    """
    data = load_failures(path)
    particles = data["particles"]
    if not isinstance(index, int) or not 0 <= index < len(particles):
        raise ConfigError(f"--particle: must be an integer in [0, {len(particles)}), got {index!r}")
    run, p = data["run"], particles[index]
    if run.get("method") == "subset":
        return replay_sample(latent_system(run, p["strategy"]), p["key"], p["z"])
    config, resolved = _run_cell(run)
    params = stratum_params(resolved.params(), p["strategy"])
    system = Episodes(resolved.name, config, params, run["event"], run["seed"], run["cell"], run["lanes"],
                      run.get("score", "distance"))
    config = system.config
    ext = replay_state(system, p["root"], p["branches"])
    root_key = np.asarray(jax.random.key_data(batch.episode_key(run["seed"], run["cell"], p["root"])))
    schedule = replay_keys(root_key, p["branches"], config.horizon)
    final, frames = _record(jnp.asarray(root_key), jnp.asarray(schedule), config, params, resolved.name,
                            system.lanes)
    return _replayed(ext, final, frames, config, params), config


__all__ = ["EVENTS", "HEADING_STRATEGIES", "LATENT_DRAWS", "NOISE_BLOCK_SECONDS", "OTHERS", "RESET_DRAWS",
           "SCORES", "SPLITTABLE", "Episodes", "LatentEpisodes", "Stratum", "check_event", "check_layout",
           "check_others", "extend_lanes", "latent_moves", "latent_state", "latent_strata", "latent_system",
           "load_failures", "monte_carlo", "noise_blocks", "noise_first_use", "noise_width", "noisy",
           "period_score", "replay", "replay_keys", "replay_sample", "replay_state", "set_inner_distance",
           "strata", "stratum_params", "without_last_segment"]
