import jax
import jax.numpy as jnp
import numpy as np

from jaxherd import numerics


def test_safe_norm_value_and_gradient_at_zero():
    assert float(numerics.safe_norm(jnp.zeros(2))) == 0.0
    g = jax.grad(lambda x: numerics.safe_norm(x))(jnp.zeros(2))
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(numerics.safe_norm(jnp.array([3.0, 4.0])), 5.0)
    np.testing.assert_allclose(jax.grad(numerics.safe_norm)(jnp.array([3.0, 4.0])), [0.6, 0.8], rtol=1e-6)


def test_unit_vector_jacobian_finite_at_zero():
    jac = jax.jacobian(numerics.unit_vector)(jnp.zeros(2))
    assert np.all(np.isfinite(jac))
    np.testing.assert_allclose(numerics.unit_vector(jnp.array([0.0, -2.0])), [0.0, -1.0])


def test_safe_div_and_sqrt_gradients():
    assert float(numerics.safe_div(1.0, 0.0, fallback=7.0)) == 7.0
    assert np.isfinite(jax.grad(lambda d: numerics.safe_div(1.0, d))(0.0))
    assert np.isfinite(jax.grad(numerics.safe_sqrt)(0.0))
    assert float(numerics.safe_sqrt(-1.0)) == 0.0
    np.testing.assert_allclose(numerics.safe_sqrt(4.0), 2.0)


def test_saturate_clips_length_only():
    v = jnp.array([3.0, 4.0])
    np.testing.assert_allclose(numerics.saturate(v, 2.5), [1.5, 2.0], rtol=1e-6)
    np.testing.assert_allclose(numerics.saturate(v, 10.0), v)
    assert np.all(np.isfinite(jax.jacobian(lambda x: numerics.saturate(x, 1.0))(jnp.zeros(2))))


def test_rot90_is_counter_clockwise():
    np.testing.assert_allclose(numerics.rot90(jnp.array([1.0, 0.0])), [0.0, 1.0])


def test_hash_uniform_is_deterministic_and_uniform():
    k0, k1 = jnp.uint32(12345), jnp.uint32(678)
    u = numerics.hash_uniform(k0, k1, jnp.arange(20000, dtype=jnp.uint32))
    again = numerics.hash_uniform(k0, k1, jnp.arange(20000, dtype=jnp.uint32))
    np.testing.assert_array_equal(u, again)
    u = np.asarray(u)
    assert u.min() >= 0.0 and u.max() < 1.0
    # 10 bins of 2,000 expected draws each: chi-square with 9 dof, 99.9 % quantile 27.9
    counts = np.histogram(u, bins=10, range=(0, 1))[0]
    assert ((counts - 2000) ** 2 / 2000).sum() < 27.9
    other = np.asarray(numerics.hash_uniform(k0, jnp.uint32(679), jnp.arange(100, dtype=jnp.uint32)))
    assert not np.allclose(u[:100], other)



def test_uniform_rows_are_jax_uniform_draws_bit_for_bit():
    """Row i's first n values are ``jax.random.uniform(keys[i], shape)`` for any shape of n values,
    and the scaled rows the draws on [0, 2 pi) and [-1, 1) (what the reset's draws rely on; the
    jitted reset is held to the oracle's jax.random draws in tests/test_reference.py)."""
    keys = jax.random.split(jax.random.key(3), 2)
    rows = numerics.uniform_rows(keys, 12)
    for i in range(2):
        for shape in ((), (6,), (6, 2)):
            n = int(np.prod(shape))
            np.testing.assert_array_equal(rows[i, :n].reshape(shape), jax.random.uniform(keys[i], shape))
        np.testing.assert_array_equal(2 * jnp.pi * rows[i, :2],
                                      jax.random.uniform(keys[i], (2,), minval=0.0, maxval=2 * jnp.pi))
        np.testing.assert_array_equal(2.0 * rows[i].reshape(6, 2) - 1.0,
                                      jax.random.uniform(keys[i], (6, 2), minval=-1.0, maxval=1.0))
