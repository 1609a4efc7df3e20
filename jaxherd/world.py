"""Obstacles: M circular slots, static or moving, evaluated in closed form at a time t.

No obstacle carries state from one period to the next: every kind of motion
(:data:`jaxherd.types.OBSTACLE_KINDS`) is a function of t alone, so a step
costs the same whatever the layout, and a centre at any t (a property test's
time grid, a figure) needs no rollout.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxherd import geometry, numerics
from jaxherd.types import OBSTACLE_KINDS, SINE, STATIC, Obstacles

WAYPOINTS = 4  # waypoints per waypoint obstacle (the cycle has as many legs)


def obstacles(c0, radius, mask, amp=None, omega=None, phase=None) -> Obstacles:
    """Static and sinusoidal obstacles ``[M]``: kind ``sine`` where ``omega > 0``.

    The fields of the other kinds are zero, with no waypoints at all
    (``waypoints [M, 0, 2]``), so the step skips the waypoint motion. ``amp``,
    ``omega`` and ``phase`` default to zero (every slot static).
    """
    m = c0.shape[0]
    zeros2 = jnp.zeros_like(c0)
    zeros = jnp.zeros(m, c0.dtype)
    amp = zeros2 if amp is None else amp
    omega = zeros if omega is None else omega
    phase = zeros if phase is None else phase
    return Obstacles(
        c0=c0, amp=amp, omega=omega, phase=phase, radius=radius, mask=mask,
        kind=jnp.where(omega > 0, SINE, STATIC).astype(jnp.int32),
        vel=zeros2, box_lo=zeros2, box_hi=zeros2,
        waypoints=jnp.zeros((m, 0, 2), c0.dtype), arc=jnp.zeros((m, 1), c0.dtype),
        speed=zeros,
    )


def periodic(x, period):
    """``x`` modulo a positive ``period``, into [0, period): x - period floor(x / period).

    Cheaper than ``jnp.mod`` (a vectorised floor instead of fmod).
    """
    return x - period * jnp.floor(x / period)


def fold(x, lo, hi):
    """Reflect ``x`` into ``[lo, hi]`` (a triangle wave of period 2 (hi - lo)).

    The closed form of a point moving at constant velocity between two walls;
    ``lo`` where the interval is empty.
    """
    width = hi - lo
    ok = width > numerics.TINY
    w = jnp.where(ok, width, 1.0)
    y = jnp.clip(periodic(x - lo, 2.0 * w), 0.0, 2.0 * w)
    return jnp.where(ok, lo + w - jnp.abs(y - w), lo)


def arc_lengths(waypoints):
    """Arc length from the first waypoint to each waypoint around the closed
    polygon ``[..., K + 1]``: 0 first, the loop's length last."""
    legs = numerics.safe_norm(jnp.roll(waypoints, -1, axis=-2) - waypoints)
    return jnp.concatenate([jnp.zeros_like(legs[..., :1]), jnp.cumsum(legs, axis=-1)], axis=-1)


def waypoint_position(waypoints, arc, speed, t):
    """Position on the closed polygon through ``waypoints [..., K, 2]`` after
    ``speed [...] * t`` of travel from the first waypoint ``[..., 2]``.

    ``arc`` is :func:`arc_lengths` of the waypoints (computed once, at reset).
    Leg k covers arc lengths [arc_k, arc_k+1), the last leg [arc_K-1, inf): a
    partition, so exactly one leg holds the point, selected by a mask (no
    gather). A polygon of length 0 (all waypoints equal) stays at its point.
    """
    starts = arc[..., :-1]
    ends = jnp.concatenate([arc[..., 1:-1], jnp.full_like(arc[..., -1:], jnp.inf)], axis=-1)
    total = arc[..., -1]
    safe_total = jnp.where(total > numerics.TINY, total, 1.0)
    s = jnp.clip(periodic(speed * t, safe_total), 0.0, safe_total)[..., None]
    on = (s >= starts) & (s < ends)
    frac = numerics.safe_div(s - starts, arc[..., 1:] - starts)
    point = waypoints + frac[..., None] * (jnp.roll(waypoints, -1, axis=-2) - waypoints)
    return jnp.sum(jnp.where(on[..., None], point, 0.0), axis=-2)


def _sine(obs: Obstacles, t):
    return obs.c0 + obs.amp * jnp.sin(obs.omega * t + obs.phase)[:, None]


def _bounce(obs: Obstacles, t):
    return fold(obs.c0 + obs.vel * t, obs.box_lo, obs.box_hi)


def _waypoint(obs: Obstacles, t):
    return waypoint_position(obs.waypoints, obs.arc, obs.speed, t)


MOTIONS = {"static": None, "sine": _sine, "bounce": _bounce, "waypoint": _waypoint}
"""The motion table: kind name -> centres ``[M, 2]`` of every slot at time t as
that kind (None: the slot stays at ``c0``), in the order of OBSTACLE_KINDS (a
kind code indexes both)."""


def obstacle_centres(obs: Obstacles, t, kinds: tuple = OBSTACLE_KINDS):
    """Obstacle centres at time ``t`` ``[M, 2]``, each by its kind (:data:`MOTIONS`).

    Only the motions of ``kinds`` (static: ``Config.obstacle_kinds``) are
    evaluated; a slot of another kind stays at ``c0``. Slots with no
    waypoints (``waypoints [M, 0, 2]``, as :func:`obstacles` makes them for
    worlds without waypoint obstacles) skip that motion too: the shape is
    static, so both choices are made at trace time.
    """
    kind = obs.kind[:, None]
    centres = obs.c0
    for code, (name, motion) in enumerate(MOTIONS.items()):
        if motion is None or name not in kinds or (name == "waypoint" and not obs.waypoints.shape[-2]):
            continue
        centres = jnp.where(kind == code, motion(obs, t), centres)
    return centres


def agent_geometry(x_A, x_D, centres, obs: Obstacles):
    """Every agent's distance to every obstacle boundary, and the unit vectors.

    Rows are the attacker (0) and the defenders (1..N); computed once a
    period, at the end of the step for the new positions, and carried in the
    :class:`jaxherd.types.State` so that the next period's capture tracking,
    plan layer and attacker share it with this period's collision test.

    Returns:
      ``(dist [N + 1, M], unit [N + 1, M, 2])`` as :func:`jaxherd.geometry.obstacle_distance`.
    """
    agents = jnp.concatenate([x_A[None], x_D], axis=0)
    return geometry.obstacle_distance(agents, centres, obs.radius, obs.mask)


def repulsion(dist, unit, gain, reach, d_floor=1e-2):
    """Sum of obstacle repulsions (the paper's F_r) from the obstacle geometry of
    some points (``dist [..., M]``, ``unit [..., M, 2]``, :func:`agent_geometry`).

    F = gain (1/d - 1/reach) u / d^2 for each obstacle whose boundary is closer
    than ``reach``; d is floored at ``d_floor`` (an agent that far in has
    collided, and that outcome ends the episode).

    Returns:
      ``force [..., 2]``.
    """
    inv_d = 1.0 / jnp.maximum(dist, d_floor)
    active = dist < reach
    mag = jnp.where(active, gain * (inv_d - 1.0 / reach) * inv_d * inv_d, 0.0)
    return jnp.sum(mag[..., None] * unit, axis=-2)
