"""Safe elementary operations: finite values *and* finite gradients everywhere.

Every guarded operation uses the double-``where`` rule: the argument of the
dangerous primitive is replaced by a harmless value *before* the primitive is
applied, so no NaN or inf is ever computed and then selected away (which would
still poison the gradient).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

TINY = 1e-12


def safe_norm(x, axis=-1, keepdims=False, min_norm=0.0):
    """Euclidean norm along ``axis`` whose gradient is finite (zero) at x = 0.

    Args:
      x: array ``[..., d]``.
      axis: reduction axis.
      keepdims: keep the reduced axis.
      min_norm: the result is ``max(norm, min_norm)``.

    Returns:
      The norm, ``[...]`` (or ``[..., 1]`` with ``keepdims``).
    """
    sq = jnp.sum(x * x, axis=axis, keepdims=keepdims)
    positive = sq > TINY
    safe_sq = jnp.where(positive, sq, 1.0)
    norm = jnp.where(positive, jnp.sqrt(safe_sq), 0.0)
    return jnp.maximum(norm, min_norm)


def unit_vector(x, axis=-1):
    """``x / |x|``, and the zero vector (with a zero Jacobian) at x = 0."""
    sq = jnp.sum(x * x, axis=axis, keepdims=True)
    positive = sq > TINY
    safe_sq = jnp.where(positive, sq, 1.0)
    return jnp.where(positive, x / jnp.sqrt(safe_sq), 0.0)


def safe_div(num, den, fallback=0.0):
    """``num / den`` where ``den != 0``, ``fallback`` elsewhere; gradients finite."""
    nonzero = jnp.abs(den) > TINY
    safe_den = jnp.where(nonzero, den, 1.0)
    return jnp.where(nonzero, num / safe_den, fallback)


def safe_sqrt(x):
    """``sqrt(max(x, 0))`` with a zero (not infinite) gradient at x <= 0."""
    positive = x > TINY
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def safe_arccos(x, eps=1e-7):
    """``arccos`` of ``x`` clipped into the open interval (-1, 1)."""
    return jnp.arccos(jnp.clip(x, -1.0 + eps, 1.0 - eps))


def saturate(v, bound):
    """The paper's Omega_u(a) = min(|a|, u) a / |a|: clip a vector's length at ``bound``."""
    norm = safe_norm(v, keepdims=True)
    scale = safe_div(jnp.minimum(norm, bound), norm, fallback=0.0)
    return v * scale


def rot90(v):
    """Rotate 2-vectors counter-clockwise by 90 degrees (the paper's matrix T)."""
    return jnp.stack([-v[..., 1], v[..., 0]], axis=-1)


def hash_uniform(k0, k1, counter):
    """Counter-based uniform draws in [0, 1) from two uint32 key words.

    A cheap integer hash (Wellons' lowbias32, applied twice) of the key and a
    counter: an episode draws a value only when it needs one, derived from its
    key and an event count, instead of splitting a PRNG key at every step. The
    same arithmetic in :mod:`jaxherd.reference` reproduces the draws exactly.

    Args:
      k0, k1: uint32 scalars (the episode key's raw words).
      counter: uint32 array of draw indices.

    Returns:
      float32 array of the shape of ``counter``.
    """
    x = jnp.asarray(counter, jnp.uint32) * jnp.uint32(0x9E3779B9) + k1
    x = _lowbias32(x ^ k0)
    x = _lowbias32(x + k1)
    return (x >> jnp.uint32(8)).astype(jnp.float32) * jnp.float32(1.0 / (1 << 24))


def uniform_rows(keys, size: int, dtype=jnp.float32):
    """``jax.random.uniform(keys[i], (size,), dtype)`` of every key ``[K]``, as one draw ``[K, size]``.

    Under JAX's partitionable threefry (its default) a draw's values are those of its
    flat counters, so ``row[:n].reshape(shape)`` equals ``jax.random.uniform(keys[i],
    shape, dtype)`` bit for bit for any ``shape`` of ``n <= size`` values, and ``a + (b -
    a) * value`` its draw on [a, b) where ``b - a`` is a power of two or ``a`` is 0
    (tests/test_numerics.py holds both). Each call of ``jax.random`` is a threefry loop
    compiled apart; one call for the draws of several keys and shapes compiles once.
    """
    return jax.vmap(lambda k: jax.random.uniform(k, (size,), dtype))(keys)


def _lowbias32(x):
    x = x ^ (x >> jnp.uint32(16))
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> jnp.uint32(15))
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> jnp.uint32(16))


def from_range(u, value):
    """The point at quantile ``u`` of a range parameter: ``lo + u (hi - lo)``.

    Args:
      u: uniform draws in [0, 1), any shape.
      value: a range parameter, ``[]`` (a fixed value: returned exactly) or
        ``[2]`` = (lo, hi).

    Returns:
      Array of the shape of ``u``.
    """
    lo_hi = jnp.broadcast_to(value, (2,))
    return lo_hi[0] + u * (lo_hi[1] - lo_hi[0])
