"""Named scenarios. ``paper``: Table I and the Section V layout of PAPER_NOTES,
randomised per episode (obstacle centres jittered by +- ``obstacle_jitter`` per
axis, moving-obstacle phases drawn when ``random_phase`` is 1); with both set
to 0 it is the paper's exact layout. The attacker's traits (strategy, escape
range, speed) are drawn from the strategy weights and ranges in Params."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxherd import attackers, numerics, sim, world
from jaxherd.types import Config, Obstacles, Params, State

# (centre x, centre y, radius, amp x, amp y, omega, phase)
PAPER_OBSTACLES = np.array([
    [7.0, 11.5, 1.0, 0.0, 0.0, 0.0, 0.0],
    [12.0, 12.0, 1.2, 0.0, 0.0, 0.0, 0.0],
    [14.5, 18.5, 1.0, 0.0, 0.0, 0.0, 0.0],
    [17.5, 13.0, 1.3, 0.0, 0.0, 0.0, 0.0],
    [10.5, 15.0, 0.6, 2.0, -2.0, 0.12, 0.0],
    [15.5, 15.5, 0.5, -2.0, 0.0, 0.15, 1.0],
])
PAPER_ATTACKER_START = (0.0, 0.0)
PAPER_DEFENDER_RING = 4.0  # [m] from the protected-area centre
PAPER_DEFENDER_BEARINGS = (-90.0, 30.0, 150.0)  # [deg], N = 3


def paper_obstacles(key, config: Config, params: Params) -> Obstacles:
    """The paper's six obstacles in the first slots of ``config.M``, randomised by ``key``."""
    k = len(PAPER_OBSTACLES)
    if config.M < k:
        raise ValueError(f"the paper scenario needs M >= {k} obstacle slots, got M={config.M}")
    dtype = params.V_A.dtype
    table = jnp.asarray(PAPER_OBSTACLES, dtype)
    k_jit, k_phase = jax.random.split(key)
    jitter = jax.random.uniform(k_jit, (k, 2), dtype, -1.0, 1.0) * params.obstacle_jitter
    moving = table[:, 5] > 0
    drawn = jax.random.uniform(k_phase, (k,), dtype, 0.0, 2 * jnp.pi)
    phase = jnp.where(moving & (params.random_phase > 0), drawn, table[:, 6])
    pad = config.M - k

    def slots(x, fill=0.0):
        return jnp.concatenate([x, jnp.full((pad,) + x.shape[1:], fill, x.dtype)])

    return world.obstacles(
        slots(table[:, :2] + jitter), slots(table[:, 2], 1.0),
        jnp.concatenate([jnp.ones(k, bool), jnp.zeros(pad, bool)]),
        amp=slots(table[:, 3:5]), omega=slots(table[:, 5]), phase=slots(phase))


def paper_defenders(config: Config, params: Params):
    """Defender starts on a 4 m ring around the protected area ``[N, 2]``.

    N = 3 uses the paper's bearings -90, 30, 150 deg; other N spread evenly from -90 deg.
    """
    if config.N == 3:
        bearings = np.deg2rad(np.array(PAPER_DEFENDER_BEARINGS))
    else:
        bearings = np.deg2rad(-90.0) + 2 * np.pi * np.arange(config.N) / config.N
    ring = jnp.asarray(np.stack([np.cos(bearings), np.sin(bearings)], -1), params.V_A.dtype)
    return params.x_P + PAPER_DEFENDER_RING * ring


def paper_state(key, config: Config, params: Params) -> State:
    """Initial state of a (randomised) paper episode.

    The obstacles use ``key`` itself (as they always have); the attacker's
    traits and the area radii use keys folded from it, so the defaults (the
    paper strategy, fixed R_e and speed) leave the paper episodes unchanged.
    """
    dtype = params.V_A.dtype
    x_A = jnp.asarray(PAPER_ATTACKER_START, dtype)
    traits = attackers.sample_traits(jax.random.fold_in(key, 1), params)
    u = jax.random.uniform(jax.random.fold_in(key, 2), (2,), dtype)
    areas = (params.x_P, numerics.from_range(u[0], params.r_P),
             params.x_T, numerics.from_range(u[1], params.r_T))
    return sim.initial_state(x_A, paper_defenders(config, params), paper_obstacles(key, config, params),
                             config, params, traits, areas)


SCENARIOS = {"paper": paper_state}


def scenario_state(name: str, key, config: Config, params: Params) -> State:
    """Initial state of the named scenario (see ``SCENARIOS``)."""
    try:
        fn = SCENARIOS[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}") from None
    return fn(key, config, params)
