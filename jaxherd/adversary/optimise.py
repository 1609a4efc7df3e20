"""The worst-case search: Adam, the cross-entropy method and random headings over one budget.

Every method ranks rollouts the same way (:func:`_score`: breaches first,
then the exact margin) and keeps the worst case for the defenders found so far.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from jaxherd.adversary import laws
from jaxherd.adversary.rollout import MASKED, Rollout, attack_rollout
from jaxherd.adversary.settings import AttackConfig
from jaxherd.types import BREACH, CONTACT, RUNNING, Config, Params, State

CEM_ELITE = 0.125
"""Share of the population kept as elites by the cross-entropy method."""
CEM_MIN_STD = 0.05
"""Floor of the cross-entropy sampling spread [rad]: it keeps exploring."""


class Search(NamedTuple):
    """What a search returns (arrays; :func:`attack` turns them into a report)."""

    theta: jax.Array  # [K] the worst attack found
    rollout: Rollout  # its evaluation
    history: jax.Array  # [steps] best exact margin so far, after each step
    breaches: jax.Array  # int32 rollouts (of restarts * steps) that ended in BREACH
    contacts: jax.Array  # int32 [2] rollouts that ended in CONTACT, and those of them the attacker closed


def _better(a: Rollout, b: Rollout):
    """Whether rollout ``a`` is a worse case for the defenders than ``b`` (breach first, then margin)."""
    a_breach, b_breach = a.outcome == BREACH, b.outcome == BREACH
    return (a_breach & ~b_breach) | ((a_breach == b_breach) & (a.margin < b.margin))


def _score(r: Rollout):
    """Rank of rollouts, worst case for the defenders lowest: breaches first, then the margin."""
    return jnp.where(r.outcome == BREACH, -MASKED, 0.0) + r.margin


def _best(theta, r: Rollout):
    """The worst case for the defenders of a population ``theta [R, K]``."""
    i = jnp.argmin(_score(r))
    return theta[i], jax.tree.map(lambda x: x[i], r)


def attacker_closed(r: Rollout):
    """Whether a rollout ended in a contact the attacker closed: its speed toward the defender was
    the larger share of the closing speed at the contact instant."""
    return (r.outcome == CONTACT) & (r.contact_speeds[..., 0] > r.contact_speeds[..., 1])


def _track(theta, r: Rollout, best_t, best_r: Rollout, count):
    """Fold a population's rollouts into the worst case so far and the counts ``[3]`` of rollouts
    that breached, ended in contact, and ended in a contact the attacker closed."""
    t_i, r_i = _best(theta, r)
    keep = _better(r_i, best_r)
    best_r = jax.tree.map(lambda a, b: jnp.where(keep, a, b), r_i, best_r)
    counted = jnp.stack([jnp.sum(r.outcome == BREACH), jnp.sum(r.outcome == CONTACT),
                         jnp.sum(attacker_closed(r))]).astype(jnp.int32)
    return jnp.where(keep, t_i, best_t), best_r, count + counted


@partial(jax.jit, static_argnames="config")
def search(key, start: State, config: Config, params: Params, attack_config: AttackConfig,
           search_key=None) -> Search:
    """Search the worst attack from ``start`` (one compiled program per method).

    Args:
      key: the episode key (passed to the step).
      start: the formed formation (:func:`escort_start`).
      config, params: the design (params traced: one compile serves every value).
      attack_config: method, budget and surrogate.
      search_key: PRNG key of the restarts and samples (default: ``key``).

    Returns:
      A :class:`Search`.
    """
    search_key = key if search_key is None else search_key
    R, K = attack_config.restarts, laws.size(attack_config.law, attack_config.segments)
    dtype = start.x_A.dtype
    lo, hi = laws.bounds(attack_config.law, attack_config.segments, dtype)

    def evaluate(theta):
        return attack_rollout(theta, key, start, config, params, attack_config)[0]

    k_init, k_loop = jax.random.split(search_key)
    theta0 = _uniform(k_init, (R, K), dtype, attack_config.law, lo, hi)
    veval = jax.vmap(evaluate)

    if attack_config.method == "adam":
        schedule = optax.cosine_decay_schedule(attack_config.learning_rate, attack_config.steps, alpha=0.05)
        opt = optax.adam(schedule)
        def loss(theta):
            r = evaluate(theta)
            return r.surrogate, r

        grad = jax.vmap(jax.grad(loss, has_aux=True))

        def adam_step(carry, _):
            theta, opt_state, best_t, best_r, count = carry
            g, r = grad(theta)
            updates, opt_state = opt.update(g, opt_state, theta)
            best_t, best_r, count = _track(theta, r, best_t, best_r, count)
            return (optax.apply_updates(theta, updates), opt_state, best_t, best_r, count), best_r.margin

        init = _initial(theta0, veval)
        carry = (theta0, opt.init(theta0), *init, jnp.zeros(3, jnp.int32))
        (_, _, best_t, best_r, count), history = jax.lax.scan(adam_step, carry, None,
                                                              length=attack_config.steps)
        return Search(best_t, best_r, history, count[0], count[1:])

    if attack_config.method == "cem":
        n_elite = max(2, int(round(CEM_ELITE * R)))

        def cem_step(carry, k):
            mean, std, best_t, best_r, count = carry
            eps = jax.random.normal(jax.random.fold_in(k_loop, k), (R, K), dtype)
            theta = mean + std * eps
            theta = theta.at[0].set(mean)  # the mean itself is always evaluated
            r = veval(theta)
            elite = theta[jnp.argsort(_score(r))[:n_elite]]
            best_t, best_r, count = _track(theta, r, best_t, best_r, count)
            new_std = jnp.maximum(jnp.std(elite, axis=0), CEM_MIN_STD)
            return (jnp.mean(elite, axis=0), new_std, best_t, best_r, count), best_r.margin

        init = _initial(theta0, veval)
        mean = init[0]  # start around the best of a uniform population
        carry = (mean, (hi - lo) / 4, *init, jnp.zeros(3, jnp.int32))
        (_, _, best_t, best_r, count), history = jax.lax.scan(cem_step, carry,
                                                              jnp.arange(attack_config.steps))
        return Search(best_t, best_r, history, count[0], count[1:])

    def random_step(carry, k):
        best_t, best_r, count = carry
        theta = _uniform(jax.random.fold_in(k_loop, k), (R, K), dtype, attack_config.law, lo, hi)
        best_t, best_r, count = _track(theta, veval(theta), best_t, best_r, count)
        return (best_t, best_r, count), best_r.margin

    worst = Rollout(jnp.asarray(MASKED, dtype), jnp.asarray(jnp.inf, dtype), jnp.asarray(jnp.inf, dtype),
                    jnp.asarray(RUNNING, jnp.int32), jnp.zeros(2, dtype))
    carry = (theta0[0], worst, jnp.zeros(3, jnp.int32))
    (best_t, best_r, count), history = jax.lax.scan(random_step, carry, jnp.arange(attack_config.steps))
    return Search(best_t, best_r, history, count[0], count[1:])


def _uniform(key, shape, dtype, law: str, lo, hi):
    """Uniform parameters in ``[lo, hi)`` (the headings' exactly as drawn before there were laws)."""
    if law == "headings":
        return jax.random.uniform(key, shape, dtype, 0.0, 2 * jnp.pi)
    return jax.random.uniform(key, shape, dtype, lo, hi)


def _initial(theta0, veval):
    """The best of the initial population: ``(theta [K], rollout)``."""
    return _best(theta0, veval(theta0))
