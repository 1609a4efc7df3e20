"""The no-contact safety filter of the worst-case attacker, and who closed the gap at a contact."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxherd import adversary, reference, scenarios
from jaxherd.adversary import safety
from jaxherd.adversary.rollout import _escort_start
from jaxherd.batch import episode_key
from jaxherd.types import CONTACT, Config, make_params
from jaxherd.validate import ConfigError

CONFIG = Config()
KEY = episode_key(0, 0, 0)
PARAMS = make_params()
V_A = float(PARAMS.V_A)
DT = CONFIG.dt
REACH = float(PARAMS.agent_radius) + (V_A + float(PARAMS.V_D)) * DT  # 0.31 m
# Attacks vmapped over their parameters (traced params: one compile serves both designs).
_rollouts = jax.jit(jax.vmap(lambda theta, start, params, acfg: adversary.attack_rollout(
    theta, KEY, start, CONFIG, params, acfg)[0], in_axes=(0, None, None, None)))


@pytest.fixture(scope="module")
def filtered():
    """4,096 random commands, defender layouts (two of three defenders near) and defender
    velocities of the period, filtered."""
    k_u, k_d, k_v = jax.random.split(jax.random.key(3), 3)
    u = jax.random.uniform(k_u, (4096, 2), minval=-1.5 * V_A, maxval=1.5 * V_A)
    x_D = jax.random.uniform(k_d, (4096, 3, 2), minval=-0.3, maxval=0.3).at[:, 2].add(5.0)
    v_D = jax.random.uniform(k_v, (4096, 3, 2), minval=-3.0, maxval=3.0)
    x_A = jnp.zeros(2)
    v = jax.jit(jax.vmap(lambda u, x, w: safety.no_contact(u, x_A, x, w, PARAMS, DT)))(u, x_D, v_D)
    return np.asarray(u), np.asarray(x_D), np.asarray(v_D), np.asarray(v)


def _toward(x_D, v_D):
    """The constraint directions of one layout (the near defenders', now and at the period's end)."""
    rel = [r for x, w in zip(x_D, v_D, strict=True) if np.linalg.norm(x) < REACH for r in (x, x + DT * w)]
    return np.array([r / np.linalg.norm(r) for r in rel]).reshape(-1, 2)


def test_filtered_velocity_is_feasible_within_the_speed_bound_and_nearest(filtered):
    u, x_D, v_D, v = filtered
    assert np.all(np.linalg.norm(v, axis=1) <= V_A * (1 + 1e-6))
    rng = np.random.default_rng(0)
    probes = rng.uniform(-V_A, V_A, (512, 2))
    probes = probes[np.linalg.norm(probes, axis=1) <= V_A]
    active = 0
    for i in range(0, len(u), 8):  # every 8th layout: the feasibility and optimality checks in NumPy
        toward = _toward(x_D[i], v_D[i])
        assert np.all(toward @ v[i] <= 1e-5 * V_A + 1e-6)
        # Nearest: no feasible velocity of the disc is closer to the command (the projection).
        ok = probes[np.all(probes @ toward.T <= 0, axis=1)] if len(toward) else probes
        if len(ok):
            assert np.linalg.norm(v[i] - u[i]) <= np.min(np.linalg.norm(ok - u[i], axis=1)) + 1e-5
        active += not np.allclose(v[i], u[i])
        np.testing.assert_allclose(v[i], reference.no_contact(u[i], np.zeros(2), x_D[i], v_D[i],
                                                              reference._as_params(PARAMS), DT), atol=2e-5)
    assert active > 100  # the constraints were on, not only the speed bound


def test_filter_jacobian_is_the_projection_and_finite_at_zero_distance():
    x_D = jnp.array([[0.15, 0.0], [5.0, 5.0], [-5.0, 5.0]])
    v_D = jnp.zeros((3, 2))
    f = jax.jit(lambda u, x: safety.no_contact(u, jnp.zeros(2), x, v_D, PARAMS, DT))
    u = jnp.array([1.0, 0.5])  # toward the near defender: its x-component is removed
    np.testing.assert_allclose(np.asarray(f(u, x_D)), [0.0, 0.5], atol=1e-7)
    np.testing.assert_allclose(np.asarray(jax.jacobian(f)(u, x_D)), [[0.0, 0.0], [0.0, 1.0]], atol=1e-7)
    # A defender on top of the attacker: no direction to it, finite value and gradients.
    on_top = x_D.at[0].set(0.0)
    jac = jax.jacobian(f, argnums=(0, 1))(u, on_top)
    assert np.all(np.isfinite(np.asarray(f(u, on_top))))
    assert all(np.all(np.isfinite(np.asarray(j))) for j in jac)


@pytest.mark.slow
def test_a_filtered_attacker_never_closes_on_a_defender():
    """Over 512 random heading sequences (K = 16, 10 s) at three times the bound, where the
    fence outruns the attacker, and the same 512 on the paper design (one program for both):
    at every contact the attacker's velocity has no component toward the defender (to
    rounding), so the defender closed the gap. Unfiltered, the attacker closes many of its
    contacts itself."""
    for beacon_speed, count in ((3.0, 512), (1.0, 512)):
        params = scenarios.scenario_params("paper", beacon_speed=beacon_speed)
        start = _escort_start("paper", KEY, CONFIG, params)
        theta = jax.random.uniform(jax.random.key(1), (count, 16), minval=0.0, maxval=2 * np.pi)
        for no_contact in (True, False):
            acfg = adversary.AttackConfig(segments=16, window=200, no_contact=no_contact)
            r = _rollouts(theta[: count if no_contact else 256], start, params, acfg)
            contact = np.asarray(r.outcome) == CONTACT
            speeds = np.asarray(r.contact_speeds)[contact]
            assert contact.sum() > 100
            if no_contact:
                assert np.all(speeds[:, 0] <= 1e-4) and np.all(speeds[:, 1] > 0)
            else:
                assert np.sum(speeds[:, 0] > speeds[:, 1]) > 10  # the attacker's doing


@pytest.mark.slow
def test_adam_gradients_are_finite_through_the_filter():
    params = scenarios.scenario_params("paper")
    start = _escort_start("paper", KEY, CONFIG, params)
    acfg = adversary.AttackConfig(segments=4, window=60, no_contact=True)

    def surrogate(theta):
        return adversary.attack_rollout(theta, KEY, start, CONFIG, params, acfg)[0].surrogate

    thetas = jax.random.uniform(jax.random.key(2), (8, 4), minval=0.0, maxval=2 * np.pi)
    grads = np.asarray(jax.jit(jax.vmap(jax.grad(surrogate)))(thetas))
    assert np.all(np.isfinite(grads)) and np.abs(grads).max() > 1e-4


def test_no_contact_must_be_a_bool():
    with pytest.raises(ConfigError, match="no_contact: must be true or false"):
        adversary.AttackConfig(no_contact=1)
