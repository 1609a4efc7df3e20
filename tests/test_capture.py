"""The capture stage against hand-derived values: potential-field tracking, the
capture-complete test and the pursuit-circle event (eager calls, nothing compiled
for the whole step)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxherd import capture, geometry
from jaxherd.types import Config, make_params

# Table I formation (N = 3): eps_D = 1.3159, eps_B = 1.6449 (tests/test_design.py pins both).
EPS_D, EPS_B = 1.3159, 1.6449
LAM = 2 * math.pi / 3
INRADIUS = EPS_B * math.cos(LAM / 2)  # 0.82245: the edges' distance from the fence centre
L_D = EPS_D - INRADIUS  # 0.49345: a defender on its target, outside its edge


def _normal(i):
    return np.array([math.cos((i + 0.5) * LAM), math.sin((i + 0.5) * LAM)])


TARGETS = np.stack([EPS_D * _normal(i) for i in range(3)])  # Xi_D^i at angles 60, 180, 300 degrees


def _complete(x_A, x_D, slot=(0, 1, 2), **over):
    return bool(capture.capture_complete(
        jnp.asarray(x_A, jnp.float32), jnp.asarray(x_D, jnp.float32), jnp.asarray(slot, jnp.int32),
        jnp.zeros(2), jnp.float32(EPS_D), jnp.float32(EPS_B), make_params(**over), 3))


def test_tracking_control_hand_value():
    # K_a = 2, K_int = 2, Gamma_int = 1, K_r = 1, Gamma_cap = 8, V_D = 3.
    # D0 (0, 0) -> target (1, 0): attraction 2 (1, 0); D1 0.5 away: K_int (1/0.5 - 1/1) (D0 - D1)
    #   = 2 (-0.5, 0) = (-1, 0); obstacle 2 m away along (0, 1): K_r (1/2 - 1/8) / 2^2 = 0.09375.
    # D1 (0.5, 0) -> (0, 1): 2 (-0.5, 1) + 2 (0.5, 0) = (0, 2).
    # D2 (5, 5) -> (5, 9): 2 (0, 4) = (0, 8), saturated at V_D: (0, 3). D2 is beyond Gamma_int.
    x_D = jnp.asarray([[0.0, 0.0], [0.5, 0.0], [5.0, 5.0]])
    targets = jnp.asarray([[1.0, 0.0], [0.0, 1.0], [5.0, 9.0]])
    obs_dist = jnp.asarray([[2.0], [geometry.FAR], [geometry.FAR]])
    obs_unit = jnp.asarray([[[0.0, 1.0]], [[1.0, 0.0]], [[1.0, 0.0]]])
    u = capture.tracking_control(x_D, targets, obs_dist, obs_unit,
                                 make_params(K_a=2.0, K_int=2.0, Gamma_int=1.0, K_r=1.0, Gamma_cap=8.0))
    np.testing.assert_allclose(np.asarray(u), [[1.0, 0.09375], [0.0, 2.0], [0.0, 3.0]], rtol=1e-6, atol=1e-7)


def test_capture_complete_at_the_formation():
    # Attacker at the centre: l_a = 0.82245, l_d = 0.49345, rho = eps_D on every edge,
    # J = l_a + alpha^2 l_d - alpha rho = 0.82245 + 0.16 * 0.49345 - 0.4 * 1.3159 = 0.37504 > 0.
    assert _complete([0.0, 0.0], TARGETS)
    # Each defender on its own target under a permutation of the slots, and not under another.
    assert _complete([0.0, 0.0], TARGETS[[1, 2, 0]], slot=(1, 2, 0))
    assert not _complete([0.0, 0.0], TARGETS, slot=(1, 2, 0))


@pytest.mark.parametrize("offset, done", [(0.14, True), (0.16, False)])
def test_capture_complete_tolerance(offset, done):
    # capture_tol = 0.15: one defender moved along its edge by 0.14 (still J > 0) or 0.16.
    x_D = TARGETS.copy()
    x_D[1] += offset * np.array([0.0, 1.0])  # edge 1's normal is (-1, 0): (0, 1) is along the edge
    assert _complete([0.0, 0.0], x_D) is done


def test_capture_complete_needs_J_positive_with_alpha_V():
    # On edge 0's normal, l_a from the edge: rho = l_a + l_d, so J(a) = (1 - a)(l_a - a l_d).
    # l_a = 0.25: J(0.4) = 0.6 (0.25 - 0.19738) = 0.03157 > 0, but J(alpha_hat = 0.65) < 0: the
    # test uses alpha_V = V_A / V_D, not the design ratio.
    x_A = (INRADIUS - 0.25) * _normal(0)
    assert _complete(x_A, TARGETS)
    # 0.7 along the edge, 0.05 inside it (inside the fence: 0.60 and 1.81 from the other edges):
    # rho = |(0.7, 0.54345)| = 0.88619, J = 0.05 + 0.16 * 0.49345 - 0.4 * 0.88619 = -0.22553.
    t0 = np.array([-_normal(0)[1], _normal(0)[0]])
    assert not _complete((INRADIUS - 0.05) * _normal(0) + 0.7 * t0, TARGETS)
    # Outside the fence (beyond beacon B_0 = (1.6449, 0)).
    assert not _complete([2.0, 0.0], TARGETS)


def test_pursuit_event_on_the_circle():
    r_pc, eps_P = jnp.asarray([1.0, 2.0]), jnp.float32(0.5)
    assert bool(capture.pursuit_event(jnp.asarray([1.0, 2.5]), r_pc, eps_P))  # |x_A - r_pc| = 0.5 exactly
    assert not bool(capture.pursuit_event(jnp.asarray([1.0, 2.49]), r_pc, eps_P))
    assert bool(capture.pursuit_event(jnp.asarray([1.31, 1.6]), r_pc, eps_P))  # |(0.31, -0.4)| = 0.506
    assert not bool(capture.pursuit_event(jnp.asarray([1.2, 1.7]), r_pc, eps_P))  # 0.36



def test_reassign_under_vmap_is_the_per_lane_assignment():
    # 14 lanes of N = 4 (the exact search); the events fire in no lane, one, or nine (more than
    # REASSIGN_LANES: the gathered rule takes several rounds). Every lane's slots must equal the
    # per-lane where(event, assign, slot), vmapped as it was before the gathering.
    config = Config(N=4)
    rng = np.random.default_rng(7)
    x_D = jnp.asarray(rng.normal(size=(14, 4, 2)) * 3, jnp.float32)
    targets = jnp.asarray(rng.normal(size=(14, 4, 2)) * 3, jnp.float32)
    V_D = jnp.asarray(rng.uniform(1.0, 3.0, size=14), jnp.float32)
    slot = jnp.asarray(np.tile([3, 2, 1, 0], (14, 1)), jnp.int32)
    gathered = jax.jit(jax.vmap(lambda *a: capture.reassign(config, *a)))
    every_lane = jax.jit(jax.vmap(lambda e, x, t, v, s: jnp.where(e, capture.assign(config, x, t, v), s)))
    fresh = every_lane(jnp.ones(14, bool), x_D, targets, V_D, slot)
    assert int(jnp.sum(jnp.any(fresh != slot, axis=1))) >= 10  # most events do change the slots
    for events in ((), (0,), (1, 2, 4, 5, 7, 8, 10, 11, 13)):
        event = jnp.zeros(14, bool).at[jnp.asarray(events, jnp.int32)].set(True)
        np.testing.assert_array_equal(gathered(event, x_D, targets, V_D, slot),
                                      every_lane(event, x_D, targets, V_D, slot))
    assert 9 > capture.REASSIGN_LANES
    one = jax.jit(lambda *a: capture.reassign(config, *a))  # one lane, unbatched; jitted (eager: op by op)
    np.testing.assert_array_equal(one(True, x_D[1], targets[1], V_D[1], slot[1]), fresh[1])
