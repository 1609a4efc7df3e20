"""A toy :class:`jaxherd.splitting.ams.System` with an exact answer: a simple random walk.

``S_0 = 0``, ``S_t = S_{t-1} +- 1`` with probability 1/2 each, for ``T``
periods; the event is ``max_t S_t >= a``. The per-period score is
``a - S_t`` (a running minimum that reaches ``<= 0`` exactly at the event).
The steps are counter-based draws from the particle's key and the period
(:func:`jaxherd.numerics.hash_uniform`), as the attacker's are in an episode,
so a clone continued with a fresh key gets a new future. Integer scores tie
often, which exercises the generalised rule for ties.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxherd import numerics
from jaxherd.splitting.ams import Extension, in_lanes


def exact(T: int, a: int) -> float:
    """``P(max_{t <= T} S_t >= a)`` for ``a >= 1``, by the reflection principle:
    ``P(S_T >= a) + P(S_T >= a + 1)`` (binomial sums, exact in float64)."""
    def tail(m):  # P(S_T >= m): at least (T + m) / 2 up-steps
        return sum(math.comb(T, u) for u in range(math.ceil((T + m) / 2), T + 1)) / 2.0**T
    return tail(a) + tail(a + 1)


class WalkState(NamedTuple):
    step: jax.Array  # int32, periods done
    x: jax.Array  # int32, the walk


@partial(jax.jit, static_argnames=("horizon", "a"))
def _extend(state: WalkState, keys, cut, new_keys, horizon: int, a: int):
    def lane(state, key, cut, new_key):
        def body(t, carry):
            s, saved, path = carry
            k = jnp.where(s.step < cut, key, new_key)
            u = numerics.hash_uniform(k[0], k[1], s.step.astype(jnp.uint32))
            stepped = s.step < horizon
            s1 = WalkState(s.step + stepped.astype(jnp.int32),
                           s.x + jnp.where(stepped, jnp.where(u < 0.5, 1, -1), 0))
            score = (a - s1.x).astype(jnp.float32)
            path = path.at[jnp.where(stepped, s.step, horizon)].set(score, mode="drop")
            saved = jax.tree.map(lambda n, o: jnp.where(stepped & (s1.step == cut), n, o), s1, saved)
            return s1, saved, path

        path = jnp.full(horizon, jnp.inf, jnp.float32)
        end, saved, path = jax.lax.fori_loop(0, horizon, body, (state, state, path))
        fresh = jnp.arange(horizon) >= state.step  # every period draws
        return saved, path, end.step - state.step, end, fresh

    return jax.vmap(lane)(state, keys, cut, new_keys)


class RandomWalk:
    """The walk as a :class:`jaxherd.splitting.ams.System` (``T`` periods, event ``max S >= a``)."""

    def __init__(self, T: int, a: int, seed: int = 0, lanes: int = 64):
        self.horizon, self.a, self.seed, self.lanes = T, a, seed, lanes

    def roots(self, ids):
        ids = np.asarray(ids)
        base = jax.random.key(self.seed)
        keys = jax.vmap(lambda i: jax.random.key_data(jax.random.fold_in(base, i)))(jnp.asarray(ids))
        keys = np.asarray(keys)
        zero = np.zeros(ids.shape, np.int32)
        return WalkState(zero, zero.copy()), keys

    def extend(self, states, keys, cut, new_keys) -> Extension:
        def run(states, keys, cut, new_keys):
            return _extend(states, keys, cut, new_keys, self.horizon, self.a)
        return in_lanes(run, self.lanes, states, keys, cut, new_keys)
