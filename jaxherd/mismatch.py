"""Model mismatch: the world the theory leaves out (docs/model.md#model-mismatch).

The paper's guarantees assume exact positions, no delay between measuring and
acting, single integrators that take any velocity below V_D at once and an
attacker no faster than the V_A the design assumed. Each of these bends here,
as pure functions of one episode:

- *sensing noise* (:func:`sensing_noise`): the controller sees every agent's
  position with zero-mean Gaussian error of ``sense_sigma`` metres per axis,
  drawn per period from a stream of the episode key of its own (counter-based
  on the period number, so an episode is reproducible and a state continued
  with another key draws other noise; in subset simulation's latent mode,
  ``Config.latent_noise_blocks > 0``, a block of periods draws it from a key
  made of the episode key and one latent coordinate, :func:`noise_key`);
- *delay* (:func:`delay_push`, :func:`delay_read`): the controller acts on the
  observation ``delay`` periods old, from a ring buffer of the last
  ``Config.delay_max + 1`` observations; before ``delay`` periods have passed
  it sees the first one;
- *inertia* (:func:`fly`): the defenders follow the commanded velocity through
  a first-order lag of time constant ``lag_tau`` (``Config.inertia = "lag"``)
  and an acceleration limit ``accel_max`` (``"accel"``, and ``"lag"`` when
  ``accel_max > 0``); the velocity flown is held over the period, so every
  path inside a period is still a straight line and the continuous-time
  events (:mod:`jaxherd.events`) stay exact;
- an *estimator* for the dual-stage controller (:func:`alpha_beta`): an α-β
  filter on the measured attacker position, whose velocity replaces the
  controller's finite difference ``(x_A - xA_prev) / dt``.

A faster attacker needs no function: ``att_speed`` above 1 is a multiple of
V_A (:mod:`jaxherd.attackers`). Each switch is static (:class:`jaxherd.types.Config`),
so a run without mismatch compiles the program it compiled before.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxherd import numerics
from jaxherd.constants import ESTIMATORS, INERTIA, NOISE_LAWS  # noqa: F401  (re-exported beside the functions)

NOISE_STREAM = 0x6E6F6973
"""Folded into the episode key for the sensing noise: a stream apart from the
attacker's counter-based draws (the key's words) and the reset's splits."""

NOISE_LATENT_STREAM = 0x6E6F697A
"""Folded into the episode key for the noise blocks' latent coordinates at reset
(:func:`latent_noise_init`), a stream apart from the noise's own."""

NOISE_ROTATION_STREAM = 0x6E6F6972
"""Folded into the noise stream for the second draw of the ``"rotation"`` law
(:func:`sensing_noise`)."""


class Seen(NamedTuple):
    """Positions as the controller sees them (one period, or a buffer of them on a leading axis)."""

    x_A: jax.Array  # [2]
    x_D: jax.Array  # [N, 2]


class Mismatch(NamedTuple):
    """What the world's mismatches carry from one period to the next; a part not switched on is None.

    ``State.mism`` holds it (None when ``Config`` switches none of them on). The
    estimator's state is the controller's (:class:`jaxherd.controllers.dual_stage.DualStageState`).
    """

    buffer: Seen | None  # [delay_max + 1, ...] the last observations, newest first
    v_D: jax.Array | None  # [N, 2] the velocity flown last period
    latent: jax.Array | None = None  # [Config.latent_noise_blocks] float32: the noise blocks' coordinates


def noise_key(key, step, latent=None, period: int = 1):
    """The key the sensing noise of period ``step`` is drawn from.

    Without ``latent``: ``fold_in(fold_in(key, NOISE_STREAM), step)``. With
    ``latent`` (``[L]`` float32, ``Mismatch.latent``) and ``b = step // period``
    (``period`` static) below ``L``, the key's noise stream is first folded with
    the bits of ``latent[b]`` (``bitcast`` to uint32), so that a new value of
    that coordinate draws new noise for the periods of block ``b`` and no other;
    the periods past the last block draw as without ``latent``.
    """
    stream = jax.random.fold_in(key, NOISE_STREAM)
    if latent is not None:
        block = step // period
        u = latent[jnp.minimum(block, latent.shape[0] - 1)]
        moved = jax.random.fold_in(stream, jax.lax.bitcast_convert_type(u, jnp.uint32))
        stream = jnp.where(block < latent.shape[0], moved, stream)
    return jax.random.fold_in(stream, step)


def latent_noise_init(key, blocks: int, shape: tuple = ()):
    """``Mismatch.latent`` at reset: ``[blocks, *shape]`` standard normals (float32) from their own
    stream of ``key`` (:data:`NOISE_LATENT_STREAM`), the law a latent vector's noise
    coordinates have (:class:`jaxherd.splitting.episodes.LatentEpisodes`); None for 0 blocks."""
    if not blocks:
        return None
    return jax.random.normal(jax.random.fold_in(key, NOISE_LATENT_STREAM), (blocks, *shape), jnp.float32)


def sensing_noise(key, step, sigma, seen: Seen, latent=None, period: int = 1, law: str = "hash") -> Seen:
    """``seen`` with zero-mean Gaussian error of standard deviation ``sigma`` on every coordinate.

    With ``latent`` and ``law`` ``"rotation"`` the error of a period of block ``b``
    (``step // period < L``) is ``sigma (cos(t) e0 + sin(t) e1)``, ``t = latent[b]``,
    ``e0`` the draw without ``latent`` (``fold_in(fold_in(key, NOISE_STREAM), step)``)
    and ``e1`` one from the stream folded with :data:`NOISE_ROTATION_STREAM`: for any
    ``t`` a standard normal pair rotated is standard normal, so the law is kept, and a
    small change of ``t`` changes the block's noise a little (``"hash"``, :func:`noise_key`:
    any change of ``t`` draws it anew). Past the last block ``t = 0``: the draw without ``latent``.
    With ``law`` ``"normal"`` (blocks of one period) ``latent[step]`` (``[N + 1, 2]``) is the
    period's standard-normal error itself, past the last block the draw without ``latent``.

    Args:
      key: the episode's key (new-style or raw ``uint32[2]``).
      step: the period number (int32): the draw is a function of (key, step) alone,
        or of (key, step, the coordinate of its block) with ``latent`` (:func:`noise_key`).
      sigma: standard deviation [m] (traced).
      seen: the true positions.
      latent, period: the noise blocks' coordinates ``[L]`` (None: none) and their length
        in periods (static).
      law: ``"hash"``, ``"rotation"`` or ``"normal"`` (static; :data:`jaxherd.constants.NOISE_LAWS`), how
        ``latent`` draws.
    """
    shape, dtype = (seen.x_D.shape[0] + 1, 2), seen.x_A.dtype
    if latent is None or law == "hash":
        e = jax.random.normal(noise_key(key, step, latent, period), shape, dtype)
    elif law == "normal":
        last = latent.shape[0] - 1
        e = jnp.where(step <= last, latent[jnp.minimum(step, last)].astype(dtype),
                      jax.random.normal(noise_key(key, step), shape, dtype))
    else:
        stream = jax.random.fold_in(key, NOISE_STREAM)
        block = step // period
        last = latent.shape[0] - 1
        t = jnp.where(block <= last, latent[jnp.minimum(block, last)], 0.0).astype(dtype)
        e0 = jax.random.normal(jax.random.fold_in(stream, step), shape, dtype)
        e1 = jax.random.normal(jax.random.fold_in(jax.random.fold_in(stream, NOISE_ROTATION_STREAM), step),
                               shape, dtype)
        e = jnp.cos(t) * e0 + jnp.sin(t) * e1
    e = e * sigma
    return Seen(seen.x_A + e[0], seen.x_D + e[1:])


def delay_periods(delay, delay_max: int):
    """The delay ``delay`` (a traced float, whole periods) as an int32 index in [0, delay_max]."""
    return jnp.clip(jnp.round(delay), 0, delay_max).astype(jnp.int32)


def delay_init(seen: Seen, delay_max: int) -> Seen:
    """A buffer of ``delay_max + 1`` copies of ``seen`` (the first observation, newest first)."""
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (delay_max + 1, *x.shape)), seen)


def delay_push(buffer: Seen, seen: Seen, first) -> Seen:
    """The buffer with ``seen`` as its newest entry and the oldest dropped.

    ``first`` (bool): this is the first observation; it fills the whole buffer,
    so that a read ``d`` periods back before ``d`` periods have passed gives it.
    """
    shifted = jax.tree.map(lambda b, x: jnp.concatenate([x[None], b[:-1]], axis=0), buffer, seen)
    filled = delay_init(seen, buffer.x_A.shape[0] - 1)
    return jax.tree.map(lambda s, f: jnp.where(first, f, s), shifted, filled)


def delay_read(buffer: Seen, d) -> Seen:
    """The observation ``d`` (int32, in [0, delay_max]) periods back."""
    return jax.tree.map(lambda b: b[d], buffer)


def accel_limit(v_prev, u, a_max, dt):
    """Velocity flown ``[..., 2]``: ``u`` reached from ``v_prev`` by a change of length at most ``a_max dt``.

    The change is clipped along its own direction (the paper's saturation Ω),
    so ``|v - v_prev| <= a_max dt``; ``a_max = inf`` returns ``u``.
    """
    return v_prev + numerics.saturate(u - v_prev, a_max * dt)


def lag(v_prev, u, tau, dt):
    """Velocity flown after one period of the lag ``tau v' = u - v`` with ``u`` held.

    ``v = u + (v_prev - u) exp(-dt / tau)``: the exact solution at the period's
    end, then held over the next period (a zero-order hold of the lag).
    """
    return v_prev - jnp.expm1(-dt / tau) * (u - v_prev)


def fly(inertia: str, v_prev, u, params, dt):
    """The defenders' velocity flown this period ``[N, 2]`` under ``Config.inertia``.

    ``"accel"``: :func:`accel_limit` with ``accel_max``; ``"lag"``: :func:`lag`
    with ``lag_tau``, then the limit when ``accel_max > 0``. Both keep
    ``|v| <= V_D`` (``v`` lies between ``v_prev`` and ``u``).
    """
    v = lag(v_prev, u, params.lag_tau, dt) if inertia == "lag" else u
    a_max = params.accel_max
    if inertia == "lag":
        a_max = jnp.where(a_max > 0, a_max, jnp.inf)
    return accel_limit(v_prev, v, a_max, dt)


def alpha_beta(x_hat, v_hat, z, dt, a, b):
    """One α-β filter update on a measured position ``z`` ``[2]``.

    Predict ``x_p = x_hat + dt v_hat``; with the residual ``r = z - x_p``,
    ``x_hat' = x_p + a r`` and ``v_hat' = v_hat + (b / dt) r``.

    Returns:
      ``(x_hat', v_hat')``.
    """
    x_p = x_hat + dt * v_hat
    r = z - x_p
    return x_p + a * r, v_hat + (b / dt) * r



def initial(config, x_A, x_D, key=None) -> Mismatch | None:
    """The world's :class:`Mismatch` at reset (None when ``config`` switches none of noise,
    delay and inertia on).

    The buffer holds the true start until the first period measures (:func:`measure`
    fills it then); the defenders stand still; the noise blocks' coordinates
    (``config.latent_noise_blocks > 0``) are :func:`latent_noise_init`'s of ``key``.
    """
    if not (config.observes or config.inertia != "none"):
        return None
    return Mismatch(
        buffer=delay_init(Seen(x_A, x_D), config.delay_max) if config.delay_max > 0 else None,
        v_D=jnp.zeros_like(x_D) if config.inertia != "none" else None,
        latent=latent_noise_init(key, config.latent_noise_blocks,
                                 (config.N + 1, 2) if config.latent_noise_law == "normal" else ()),
    )


def measure(key, step, mism: Mismatch, true: Seen, config, params):
    """What the controller sees this period: the true positions with noise, then delayed.

    Args:
      key: the episode's key; step: the period number (int32).
      mism: the carried :class:`Mismatch`; true: the true positions.
      config: static (``noise``, ``delay_max``, ``latent_noise_period``, ``latent_noise_law``); params: traced
        (``sense_sigma``, ``delay``).

    Returns:
      ``(measured, seen, mism)``: the positions measured this period (before the
      delay), those the controller acts on, and the new :class:`Mismatch`.
    """
    if config.noise:
        measured = sensing_noise(key, step, params.sense_sigma, true, mism.latent, config.latent_noise_period,
                                 config.latent_noise_law)
    else:
        measured = true
    seen, buffer = measured, mism.buffer
    if config.delay_max > 0:
        buffer = delay_push(buffer, measured, step == 0)
        seen = delay_read(buffer, delay_periods(params.delay, config.delay_max))
    return measured, seen, mism._replace(buffer=buffer)
