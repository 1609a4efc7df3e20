"""The attacker of Section V (PAPER_NOTES): risk-averse APF evasion from any
defender within R_e, otherwise a drive for the protected area (capture) or
random breakthrough headings held 0.5-2 s (escort), a share of them aimed at a
fence vertex; always at full speed, with mild obstacle avoidance."""

from __future__ import annotations

import jax.numpy as jnp

from jaxherd import numerics, world

AVOID_WEIGHT = 0.3  # weight of obstacle avoidance against the drive ("mild")


def draw_segment(k0, k1, count, params, n: int):
    """Heading segment number ``count``: hold time, aimed vertex (-1: none), angle.

    Three counter-based draws from the episode key words, made only when a new
    segment starts (see :func:`jaxherd.numerics.hash_uniform`).
    """
    u = numerics.hash_uniform(k0, k1, count * jnp.uint32(3) + jnp.arange(3, dtype=jnp.uint32))
    hold = params.hold_min + u[0] * (params.hold_max - params.hold_min)
    vertex = jnp.where(u[1] < params.vertex_prob,
                       jnp.minimum((u[2] * n).astype(jnp.int32), n - 1), -1)
    return hold, vertex, 2 * jnp.pi * u[2]


def evasion(x_A, x_D, R_e):
    """APF evasion force from defenders within R_e, and whether any is that close."""
    diff = x_A - x_D
    rho = numerics.safe_norm(diff)
    near = rho < R_e
    r = jnp.maximum(rho, 1e-3)
    mag = jnp.where(near, (1.0 / r - 1.0 / R_e) / r**2, 0.0)
    return jnp.sum(mag[:, None] * numerics.unit_vector(diff), axis=0), jnp.any(near)


def paper_attacker(x_A, x_D, escorting, beacons, vertex, angle, centres, obstacles, params):
    """Attacker velocity ``[2]``, saturated at att_speed * V_A."""
    p = params
    f_ev, evading = evasion(x_A, x_D, p.R_e)
    to_goal = numerics.unit_vector(p.x_P - x_A)
    aim = numerics.unit_vector(beacons[jnp.maximum(vertex, 0)] - x_A)
    free = jnp.stack([jnp.cos(angle), jnp.sin(angle)]).astype(x_A.dtype)
    breakthrough = jnp.where(vertex >= 0, aim, free)
    drive = jnp.where(escorting, breakthrough, to_goal)
    f_obs, _ = world.repulsion(x_A, centres, obstacles, 1.0, p.att_avoid_range)
    wish = jnp.where(evading, numerics.unit_vector(f_ev), drive) + AVOID_WEIGHT * f_obs
    return p.att_speed * p.V_A * numerics.unit_vector(wish)
