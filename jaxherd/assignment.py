"""Defender-to-target assignment at each pursuit-circle event.

The paper's MIQCP minimises travel time plus the overlap length of pairs of
paths; the overlap of two generic straight paths is zero, so (docs/controller.md) a
penalty per pair of crossing paths is the useful substitute. For N <= 6 all N!
permutations are enumerated (exact); beyond, the linear part is solved by
``optax.assignment.hungarian_algorithm``.
"""

from __future__ import annotations

import itertools

import jax.numpy as jnp
import numpy as np
from optax import assignment as optax_assignment

from jaxherd import numerics


def permutations(n: int) -> np.ndarray:
    """All permutations of ``range(n)`` as an ``[n!, n]`` int32 array (static)."""
    return np.array(list(itertools.permutations(range(n))), dtype=np.int32)


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def segments_cross(a, b, c, d):
    """Whether segments ab and cd cross properly (shared end points do not count)."""
    o1 = _cross(b - a, c - a)
    o2 = _cross(b - a, d - a)
    o3 = _cross(d - c, a - c)
    o4 = _cross(d - c, b - c)
    return (o1 * o2 < 0) & (o3 * o4 < 0)


def travel_cost(x_D, targets, V_D):
    """Straight-line travel time from every defender to every target ``[N, N]``."""
    return numerics.safe_norm(x_D[:, None, :] - targets[None, :, :]) / V_D


def assign_exact(x_D, targets, V_D, crossing_penalty):
    """Exact minimum of travel time + ``crossing_penalty`` per crossing pair.

    Returns:
      ``slot [N]`` int32: defender i goes to target ``slot[i]``.
    """
    n = x_D.shape[0]
    perms = jnp.asarray(permutations(n))
    cost = travel_cost(x_D, targets, V_D)
    rows = jnp.arange(n)
    linear = jnp.sum(cost[rows[None, :], perms], axis=-1)
    # crosses[i, j, k, l]: path i -> j crosses path k -> l.
    a = x_D[:, None, None, None, :]
    b = targets[None, :, None, None, :]
    c = x_D[None, None, :, None, :]
    d = targets[None, None, None, :, :]
    crosses = segments_cross(a, b, c, d)
    iu, ku = np.triu_indices(n, k=1)
    n_cross = jnp.sum(crosses[iu[None, :], perms[:, iu], ku[None, :], perms[:, ku]], axis=-1)
    total = linear + crossing_penalty * n_cross
    return perms[jnp.argmin(total)]


def assign_hungarian(x_D, targets, V_D):
    """Minimum total travel time by the Hungarian algorithm (any N)."""
    i, j = optax_assignment.hungarian_algorithm(travel_cost(x_D, targets, V_D))
    return jnp.zeros(x_D.shape[0], jnp.int32).at[i].set(j.astype(jnp.int32))
