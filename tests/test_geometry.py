import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxherd import geometry

coord = st.floats(-10, 10, allow_nan=False, width=32)
ratio = st.floats(0.05, 0.95)


@settings(max_examples=200, deadline=None)
@given(coord, coord, coord, coord, ratio, st.floats(0, 2 * np.pi))
def test_apollonius_circle_points_have_distance_ratio_alpha(ax, ay, dx, dy, alpha, theta):
    x_A, x_D = np.array([ax, ay]), np.array([dx, dy])
    if np.linalg.norm(x_A - x_D) < 0.1:  # float32: keep the cancellation error small
        return
    centre, radius = geometry.apollonius(jnp.asarray(x_A), jnp.asarray(x_D), alpha)
    p = np.asarray(centre) + float(radius) * np.array([np.cos(theta), np.sin(theta)])
    np.testing.assert_allclose(np.linalg.norm(p - x_A) / np.linalg.norm(p - x_D), alpha, rtol=1e-3)


def test_apollonius_hand_value():
    # x_A = 0, x_D = (3, 0), alpha = 1/2: centre (-1, 0), radius 2
    c, r = geometry.apollonius(jnp.zeros(2), jnp.array([3.0, 0.0]), 0.5)
    np.testing.assert_allclose(c, [-1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(r, 2.0, rtol=1e-6)


@settings(max_examples=300, deadline=None)
@given(st.floats(0.01, 5), st.floats(0.01, 5), st.floats(-5, 5), st.floats(-5, 5), ratio)
def test_sign_of_J_is_whether_the_apollonius_disc_meets_the_edge_line(l_a, l_d, xa, xd, alpha):
    # Edge line y = 0, outward normal (0, -1): the attacker above, the defender below.
    with jax.enable_x64(True):
        _check_J_sign(l_a, l_d, xa, xd, alpha)


def _check_J_sign(l_a, l_d, xa, xd, alpha):
    x_A = jnp.array([xa, l_a], jnp.float64)
    x_D = jnp.array([xd, -l_d], jnp.float64)
    t, n_out = jnp.array([1.0, 0.0]), jnp.array([0.0, -1.0])
    ev = geometry.edge_variables(x_A, x_D, jnp.zeros(2), t, n_out)
    np.testing.assert_allclose([ev["l_a"], ev["l_d"]], [l_a, l_d], rtol=1e-6)
    J = float(geometry.judgment_positions(ev["l_a"], ev["l_d"], ev["rho"], alpha))
    J_paper = float(geometry.judgment(ev["l_a"], ev["l_d"], ev["sin_phi"], alpha))
    np.testing.assert_allclose(J, J_paper, rtol=1e-9, atol=1e-12)
    centre, radius = geometry.apollonius(x_A, x_D, alpha)
    gap = float(centre[1] - radius)  # disc lies above y = 0 iff gap > 0
    if abs(gap) > 1e-6:
        assert (J > 0) == (gap > 0)
    np.testing.assert_allclose(J / (1 - alpha**2), gap, rtol=1e-8, atol=1e-10)


def test_edge_frames_outward_normals_and_ccw_directions():
    for n in (3, 5, 8):
        t, n_out = geometry.edge_frames(n)
        B = geometry.beacons(jnp.zeros(2), 1.0, n)
        edge = jnp.roll(B, -1, axis=0) - B
        np.testing.assert_allclose(t, edge / jnp.linalg.norm(edge, axis=-1, keepdims=True), atol=1e-6)
        mid = 0.5 * (B + jnp.roll(B, -1, axis=0))
        assert np.all(np.sum(np.asarray(mid * n_out), -1) > 0)  # points away from the centre


def test_polygon_inner_distance():
    n = 3
    B = geometry.beacons(jnp.zeros(2), 2.0, n)
    _, n_out = geometry.edge_frames(n)
    np.testing.assert_allclose(geometry.polygon_inner_distance(jnp.zeros(2), B, n_out), 1.0, rtol=1e-6)
    assert float(geometry.polygon_inner_distance(jnp.array([5.0, 0.0]), B, n_out)) < 0
    np.testing.assert_allclose(geometry.polygon_inner_distance(B[1], B, n_out), 0.0, atol=1e-6)


def test_obstacle_distance_and_masked_slot():
    d, u = geometry.obstacle_distance(jnp.array([3.0, 0.0]), jnp.array([[0.0, 0.0], [9.0, 9.0]]),
                                      jnp.array([1.0, 1.0]), jnp.array([True, False]))
    np.testing.assert_allclose(d[0], 2.0)
    assert float(d[1]) == geometry.FAR
    np.testing.assert_allclose(u[0], [1.0, 0.0])


def test_geometry_gradients_finite_at_singular_inputs():
    t, n_out = jnp.array([1.0, 0.0]), jnp.array([0.0, -1.0])

    def J_of(x_A, x_D):
        ev = geometry.edge_variables(x_A, x_D, jnp.zeros(2), t, n_out)
        return geometry.judgment_positions(ev["l_a"], ev["l_d"], ev["rho"], 0.4) + ev["sin_phi"]

    for x_A, x_D in [(jnp.zeros(2), jnp.zeros(2)),  # coincident players on the edge
                     (jnp.array([1.0, 0.0]), jnp.array([2.0, 0.0])),  # both on the edge line
                     (jnp.array([0.0, 1.0]), jnp.array([0.0, 1.0]))]:  # coincident, same side
        g = jax.grad(J_of, argnums=(0, 1))(x_A, x_D)
        assert all(np.all(np.isfinite(x)) for x in g)
    g = jax.grad(lambda a: geometry.apollonius(a, a, 0.5)[1])(jnp.ones(2))
    assert np.all(np.isfinite(g))
    g = jax.grad(lambda p: geometry.obstacle_distance(p, jnp.zeros((1, 2)), jnp.ones(1),
                                                      jnp.ones(1, bool))[0].sum())(jnp.zeros(2))
    assert np.all(np.isfinite(g))
