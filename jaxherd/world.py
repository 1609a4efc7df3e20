"""Obstacles: M circular slots, static or moving, evaluated at a time t."""

from __future__ import annotations

import jax.numpy as jnp

from jaxherd import geometry
from jaxherd.types import Obstacles


def obstacle_centres(obs: Obstacles, t):
    """Obstacle centres at time ``t``: c0 + amp * sin(omega t + phase) ``[M, 2]``."""
    return obs.c0 + obs.amp * jnp.sin(obs.omega * t + obs.phase)[:, None]


def repulsion(p, centres, obs: Obstacles, gain, reach, d_floor=1e-2):
    """Sum of obstacle repulsions on points ``p [..., 2]`` (the paper's F_r).

    F = gain (1/d - 1/reach) u / d^2 for each obstacle whose boundary is closer
    than ``reach``; d is floored at ``d_floor`` (an agent that far in has
    collided, and that outcome ends the episode).

    Returns:
      ``(force [..., 2], clearance [...])`` with the clearance the smallest
      distance to any obstacle boundary.
    """
    dist, unit = geometry.obstacle_distance(p, centres, obs.radius, obs.mask)
    inv_d = 1.0 / jnp.maximum(dist, d_floor)
    active = dist < reach
    mag = jnp.where(active, gain * (inv_d - 1.0 / reach) * inv_d * inv_d, 0.0)
    return jnp.sum(mag[..., None] * unit, axis=-2), jnp.min(dist, axis=-1, initial=geometry.FAR)
