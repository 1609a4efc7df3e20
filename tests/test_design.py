import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxherd import cli, design, geometry


def test_table_one_design():
    d = design.design(0.65, 2.0, 0.5, 1.2, 3.0, 3)
    assert not bool(d.wide)
    np.testing.assert_allclose(d.eps_D, 1.3159, atol=1e-4)
    np.testing.assert_allclose(d.l_xi_min, 0.4935, atol=1e-4)
    np.testing.assert_allclose(d.eps_B, 1.6449, atol=1e-4)
    np.testing.assert_allclose(d.V_B, 0.4545, atol=1e-4)
    # the paper's neighbour spacing sqrt(3) eps_D = 2.27 m
    assert 2.27 <= math.sqrt(3) * float(d.eps_D) < 2.28


def test_design_cli_json(capsys):
    assert cli.main(["design", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key, want in dict(eps_D=1.3159, l_xi_min=0.4935, eps_B=1.6449, V_B=0.4545).items():
        assert abs(out[key] - want) < 1e-4, key


def test_wide_case_hand_derived():
    # N = 6, lambda/2 = 30 deg < Psi = asin 0.65 = 40.54 deg: first case of eps_D.
    # eps_D = K_p eps_P [sin 30 * 0.65 / sqrt(1 - 0.4225) + cos 30] = 0.427669 + 0.866025
    d = design.design(0.65, 2.0, 0.5, 1.2, 3.0, 6)
    assert bool(d.wide)
    np.testing.assert_allclose(d.eps_D, 1.293694, atol=1e-5)
    # chi = (0.25 + 0.5775 eps_D^2) / eps_D = 0.940353 -> eta* = 0.347129 < pi/6: used
    np.testing.assert_allclose(d.chi, 0.940353, atol=1e-5)
    np.testing.assert_allclose(d.eta_star, 0.347129, atol=1e-5)
    assert bool(d.eta_star_used)
    # f(0) = 0.481027, f(pi/6) = 0.481586, f(eta*) = 0.479535 is the minimum
    np.testing.assert_allclose(d.l_xi_min, 0.479535, atol=1e-5)
    np.testing.assert_allclose(d.eps_B, (1.293694 - 0.479535) / math.cos(math.pi / 6), atol=1e-5)


def test_theorem3_bound_and_no_guarantee_region():
    np.testing.assert_allclose(design.beacon_speed_bound(0.65, 1.2, 3.0), 0.75 / 1.65, rtol=1e-6)
    # capped at V_A when the defenders are very fast
    np.testing.assert_allclose(design.beacon_speed_bound(0.9, 1.0, 100.0), 1.0)
    assert float(design.beacon_speed_bound(0.4, 1.2, 3.0)) == pytest.approx(0.0, abs=1e-7)
    assert float(design.beacon_speed_bound(0.3, 1.2, 3.0)) < 0


@pytest.mark.parametrize("n", [3, 4, 6])
def test_formation_keeps_J_nonnegative_on_the_pursuit_circle(n):
    """eps_B is the circumradius: J(alpha_hat) >= 0 for every attacker on the pursuit
    circle against a defender on its target, and tight (min ~ 0) by construction."""
    a, K_p, eps_P = 0.65, 2.0, 0.5
    d = design.design(a, K_p, eps_P, 1.2, 3.0, n)
    centre = jnp.zeros(2)
    B = geometry.beacons(centre, d.eps_B, n)
    t, n_out = geometry.edge_frames(n)
    targets = geometry.formation_targets(centre, d.eps_D, n)
    bisector = (0.5) * 2 * jnp.pi / n
    eta = jnp.linspace(-jnp.pi / n, jnp.pi / n, 401)
    x_A = eps_P * jnp.stack([jnp.cos(bisector + eta), jnp.sin(bisector + eta)], -1)
    ev = jax.vmap(lambda xa: geometry.edge_variables(xa, targets[0], B[0], t[0], n_out[0]))(x_A)
    J = geometry.judgment_positions(ev["l_a"], ev["l_d"], ev["rho"], a)
    assert float(J.min()) > -1e-5
    assert float(J.min()) < 1e-3


@pytest.mark.parametrize("alpha_hat", [0.65, math.sin(math.pi / 3), 0.999, 0.05])
def test_design_gradients_finite(alpha_hat):
    def eps_B(x):
        return design.design(x[0], x[1], x[2], 1.2, 3.0, 3).eps_B

    g = jax.grad(eps_B)(jnp.array([alpha_hat, 2.0, 0.5]))
    assert np.all(np.isfinite(g))


def test_design_gradient_matches_finite_difference():
    def f(x):
        d = design.design(x[0], x[1], x[2], 1.2, 3.0, 3)
        return d.eps_B + d.V_B

    x = jnp.array([0.65, 2.0, 0.5], jnp.float32)
    g = np.asarray(jax.grad(f)(x))
    h = 1e-3
    fd = [(float(f(x.at[i].add(h))) - float(f(x.at[i].add(-h)))) / (2 * h) for i in range(3)]
    np.testing.assert_allclose(g, fd, rtol=2e-2, atol=1e-3)


def test_design_vmaps_over_alpha_hat():
    a = jnp.linspace(0.45, 0.95, 11)
    d = jax.vmap(lambda x: design.design(x, 2.0, 0.5, 1.2, 3.0, 3))(a)
    one = design.design(a[3], 2.0, 0.5, 1.2, 3.0, 3)
    np.testing.assert_allclose(d.eps_B[3], one.eps_B, rtol=1e-6)
    assert np.all(np.diff(np.asarray(d.V_B)) > 0)
