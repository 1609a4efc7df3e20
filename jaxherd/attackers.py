"""Attacker strategies (:data:`jaxherd.types.STRATEGIES`), one compiled function
for all of them: the strategy is a traced code drawn per episode.

Every strategy shares the risk-averse part of the Section V attacker
(docs/controller.md): APF evasion from any defender within its escape range R_e
(both stages; it is what makes herding possible), and mild obstacle
avoidance. In the capture stage every strategy drives for the protected area
(there is no fence to break yet); in the escort they differ:

- ``paper``: random breakthrough headings held ``hold_min``-``hold_max`` s, a
  share ``vertex_prob`` of them aimed at a fence vertex.
- ``vertex``: the fence vertex between the two adjacent defenders nearest to it.
- ``otp``: the optimal target point (Appendix A) of the edge with the
  smallest risk margin RM = J / (1 - a^2), a the attacker's own speed ratio:
  the foot of that defender's Apollonius centre on the edge, clipped to it.
- ``dash``: one fixed heading, drawn at reset.
- ``feint``: alternates between two headings drawn at reset, switching at the
  random segment ends of ``paper`` (counter-based draws).
- ``goal``: keeps driving for the protected area.
- ``wander``: ``paper``'s headings, but while it evades (escort only) it keeps
  leaning toward its current heading: its wish is the evasion direction plus
  ``wander_lean`` times the heading. Every other strategy's evasion ignores its
  drive, so its path has no randomness while a defender is within R_e; this
  one's path draws there too (rare-event splitting needs that:
  docs/rare.md).

Each episode also draws its escape range and its speed fraction (the attacker
always moves at exactly speed_fraction * V_A, at most V_A unless ``att_speed`` > 1 asks for a
faster attacker than the design assumed: jaxherd.mismatch).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxherd import geometry, numerics, world
from jaxherd.types import STRATEGIES, WANDER, Params

AVOID_WEIGHT = 0.3  # weight of obstacle avoidance against the drive ("mild")


class Traits(NamedTuple):
    """One episode's attacker, drawn at reset (stored in the State)."""

    strategy: jax.Array  # int32 index into STRATEGIES
    escape_range: jax.Array  # R_e
    speed_fraction: jax.Array  # of V_A
    headings: jax.Array  # [2] dash heading; feint alternates between the two [rad]


def draw_strategy(u, params: Params):
    """Strategy code at uniform quantile ``u``: the inverse CDF of the normalised
    weights (a zero-weight strategy is never drawn)."""
    cum = jnp.cumsum(params.weights)
    code = jnp.sum(cum <= u * cum[-1])
    last = len(STRATEGIES) - 1 - jnp.argmax(params.weights[::-1] > 0)  # u * cum[-1] may round to cum[-1]
    return jnp.minimum(code, last).astype(jnp.int32)


def sample_traits(key, params: Params) -> Traits:
    """Draw an episode's strategy, escape range, speed fraction and headings."""
    # rows: strategy, R_e, speed, headings; each row's first value is uniform(key_i, ()), bit for bit
    u = numerics.uniform_rows(jax.random.split(key, 4), 2, params.V_A.dtype)
    return Traits(
        strategy=draw_strategy(u[0, 0], params),
        escape_range=numerics.from_range(u[1, 0], params.R_e),
        speed_fraction=numerics.from_range(u[2, 0], params.att_speed),
        headings=2 * jnp.pi * u[3],  # uniform(key_3, (2,), dtype, 0, 2 pi)
    )


def nominal_traits(params: Params) -> Traits:
    """A deterministic attacker: the heaviest strategy, mid-range R_e and speed, headings 0."""
    dtype = params.V_A.dtype
    return Traits(
        strategy=jnp.argmax(params.weights).astype(jnp.int32),
        escape_range=numerics.from_range(jnp.asarray(0.5, dtype), params.R_e),
        speed_fraction=numerics.from_range(jnp.asarray(0.5, dtype), params.att_speed),
        headings=jnp.zeros(2, dtype),
    )


def draw_segment(k0, k1, count, params, n: int, latent=None):
    """Heading segment number ``count``: hold time, aimed vertex (-1: none), angle.

    Three counter-based draws from the episode key words and ``count`` (see
    :func:`jaxherd.numerics.hash_uniform`), used only when a new segment starts.
    ``latent`` (``[L]`` uniforms, ``State.latent``; None: none) replaces the
    draws of counter ``< L``: draw ``j`` of segment ``count`` is
    ``latent[3 count + j]`` where that exists, the hash's past it.
    """
    counter = count * jnp.uint32(3) + jnp.arange(3, dtype=jnp.uint32)
    u = numerics.hash_uniform(k0, k1, counter)
    if latent is not None:
        size = latent.shape[0]
        u = jnp.where(counter < size, latent[jnp.minimum(counter, size - 1)], u)
    hold = params.hold_min + u[0] * (params.hold_max - params.hold_min)
    vertex = jnp.where(u[1] < params.vertex_prob,
                       jnp.minimum((u[2] * n).astype(jnp.int32), n - 1), -1)
    return hold, vertex, 2 * jnp.pi * u[2]


def advance_segment(k0, k1, escorting, timer, count, vertex, angle, dt, params, n: int, latent=None):
    """Start a new heading segment whenever the current one has run out (escort only;
    ``latent``: :func:`draw_segment`).

    Returns:
      ``(timer, count, vertex, angle)`` after this period; ``count`` is the
      number of segments drawn, so the current one is number ``count - 1``.
    """
    new = escorting & (timer <= 0)
    hold, v, a = draw_segment(k0, k1, count, params, n, latent)
    vertex = jnp.where(new, v, vertex)
    angle = jnp.where(new, a, angle)
    timer = jnp.where(new, hold, timer) - jnp.where(escorting, dt, 0.0)
    return timer, count + new.astype(jnp.uint32), vertex, angle


def evasion(x_A, x_D, R_e):
    """APF evasion force from defenders within R_e, and whether any is that close."""
    diff = x_A - x_D
    rho = numerics.safe_norm(diff)
    near = rho < R_e
    r = jnp.maximum(rho, 1e-3)
    mag = jnp.where(near, (1.0 / r - 1.0 / R_e) / r**2, 0.0)
    return jnp.sum(mag[:, None] * numerics.unit_vector(diff), axis=0), jnp.any(near)


def _pick(onehot, rows):
    """``rows[k]`` for the one True of ``onehot [n]`` (a masked sum: cheaper than a gather under vmap)."""
    return jnp.sum(jnp.where(onehot[:, None], rows, 0.0), axis=0)


def guards(slot):
    """``guards [N, N]``: ``guards[d, i]`` is True when defender d guards edge i."""
    return slot[:, None] == jnp.arange(slot.shape[0])


def vertex_target(x_A, x_D, slot, beacons):
    """The fence vertex between the two adjacent defenders nearest to the attacker.

    Vertex k joins edges k - 1 and k; its pair is the two defenders guarding
    them, and the nearest pair has the smallest sum of distances to x_A.

    Returns:
      ``(vertex [2], k)``.
    """
    to_defender = numerics.safe_norm(x_A - x_D)
    d = jnp.sum(jnp.where(guards(slot), to_defender[:, None], 0.0), axis=0)  # [N] per edge
    k = jnp.argmin(d + jnp.roll(d, 1))
    return _pick(jnp.arange(beacons.shape[0]) == k, beacons), k


def edge_frames_of(slot, beacons):
    """Each defender's edge: start vertex, unit direction, outward normal ``[N, 2]`` each."""
    own = guards(slot).astype(beacons.dtype)
    t_all, n_all = geometry.edge_frames(beacons.shape[0], beacons.dtype)
    return own @ beacons, own @ t_all, own @ n_all


def otp_target(x_A, x_D, slot, beacons, alpha):
    """Optimal target point of the edge with the smallest risk margin.

    The Apollonius disc of (x_A, guard) comes closest to the edge line (or
    crosses it deepest) at the foot of its centre; that foot, clipped to the
    edge, is where the attacker has the largest advantage.

    Returns:
      ``(point [2], d)`` with ``d`` the defender whose edge it is on.
    """
    start, direction, normal = edge_frames_of(slot, beacons)
    ev = geometry.edge_variables(x_A, x_D, start, direction, normal)
    J = geometry.judgment_positions(ev["l_a"], ev["l_d"], ev["rho"], alpha)
    d = jnp.argmin(J)  # the same edge as the smallest J / (1 - a^2)
    chosen = jnp.arange(x_D.shape[0]) == d
    start, direction = _pick(chosen, start), _pick(chosen, direction)
    length = numerics.safe_norm(beacons[1] - beacons[0])  # every edge of the regular fence
    centre, _ = geometry.apollonius(x_A, _pick(chosen, x_D), alpha)
    s = jnp.clip(jnp.sum((centre - start) * direction), 0.0, length)
    return start + s * direction, d


def _heading(angle, dtype):
    return jnp.stack([jnp.cos(angle), jnp.sin(angle)]).astype(dtype)


class Situation(NamedTuple):
    """What an escort drive sees (one period, one episode)."""

    x_A: jax.Array  # [2]
    x_D: jax.Array  # [N, 2]
    slot: jax.Array  # [N] each defender's edge
    beacons: jax.Array  # [N, 2] fence vertices
    seg_vertex: jax.Array  # current heading segment: aimed vertex (-1: none),
    seg_angle: jax.Array  # free angle
    seg_count: jax.Array  # and number of segments drawn
    traits: Traits
    x_P: jax.Array  # [2] protected-area centre
    params: Params


def _paper(s: Situation):
    aim = numerics.unit_vector(s.beacons[jnp.maximum(s.seg_vertex, 0)] - s.x_A)
    return jnp.where(s.seg_vertex >= 0, aim, _heading(s.seg_angle, s.x_A.dtype))


def _vertex(s: Situation):
    return numerics.unit_vector(vertex_target(s.x_A, s.x_D, s.slot, s.beacons)[0] - s.x_A)


def _otp(s: Situation):
    alpha = s.traits.speed_fraction * s.params.V_A / s.params.V_D
    return numerics.unit_vector(otp_target(s.x_A, s.x_D, s.slot, s.beacons, alpha)[0] - s.x_A)


def _dash(s: Situation):
    return _heading(s.traits.headings[0], s.x_A.dtype)


def _feint(s: Situation):
    return _heading(s.traits.headings[(s.seg_count + 1) % 2], s.x_A.dtype)


def _goal(s: Situation):
    return numerics.unit_vector(s.x_P - s.x_A)


DRIVES = {"paper": _paper, "vertex": _vertex, "otp": _otp, "dash": _dash, "feint": _feint, "goal": _goal,
          "wander": _paper}
"""The strategy table: name -> unit escort drive ``[2]`` of a :class:`Situation`, in the
order of STRATEGIES (a strategy code indexes both)."""


def escort_drive(situation: Situation, strategies: tuple = STRATEGIES):
    """The unit escort drive ``[2]`` of the episode's strategy.

    Only the ``strategies`` (static, a subset of STRATEGIES in its order:
    ``Config.strategies``) are evaluated and the episode's own is picked; an
    episode of another strategy gets the first of them, or the last where they
    are the first of STRATEGIES (the general step); it cannot be drawn where
    the subset holds every strategy of positive weight
    (:func:`jaxherd.batch.run_config`).
    """
    if len(strategies) == 1:
        return DRIVES[strategies[0]](situation)
    drives = jnp.stack([DRIVES[name](situation) for name in strategies])
    if strategies == STRATEGIES[:len(strategies)]:  # the code is the row (the general step)
        return drives[situation.traits.strategy]
    row = jnp.asarray([strategies.index(name) if name in strategies else 0 for name in STRATEGIES], jnp.int32)
    return drives[row[situation.traits.strategy]]


def attacker_velocity(x_A, x_D, slot, escorting, beacons, seg_vertex, seg_angle, seg_count,
                      traits: Traits, x_P, obs_dist, obs_unit, params: Params,
                      strategies: tuple = STRATEGIES):
    """Attacker velocity ``[2]`` of magnitude speed_fraction * V_A.

    Args:
      x_A: attacker ``[2]``; x_D: defenders ``[N, 2]``; slot: each defender's edge ``[N]``.
      escorting: bool, the escort stage (else capture: drive for the protected area).
      beacons: fence vertices ``[N, 2]``.
      seg_vertex, seg_angle, seg_count: the current heading segment (``paper``, ``feint``, ``wander``).
      traits: the episode's :class:`Traits`.
      x_P: protected-area centre ``[2]``.
      obs_dist, obs_unit: the attacker's obstacle geometry ``[M]``, ``[M, 2]``
        (row 0 of :func:`jaxherd.world.agent_geometry`).
      strategies: the strategies compiled (static; :func:`escort_drive`).
    """
    p = params
    f_ev, evading = evasion(x_A, x_D, traits.escape_range)
    situation = Situation(x_A, x_D, slot, beacons, seg_vertex, seg_angle, seg_count, traits, x_P, p)
    drive = jnp.where(escorting, escort_drive(situation, strategies), numerics.unit_vector(x_P - x_A))
    f_obs = world.repulsion(obs_dist, obs_unit, 1.0, p.att_avoid_range)
    evade = numerics.unit_vector(f_ev)
    if "wander" in strategies:  # a select, so the other strategies' bits do not depend on it
        lean = escorting & (traits.strategy == WANDER)
        evade = jnp.where(lean, evade + p.wander_lean * drive, evade)
    wish = jnp.where(evading, evade, drive) + AVOID_WEIGHT * f_obs
    return traits.speed_fraction * p.V_A * numerics.unit_vector(wish)
