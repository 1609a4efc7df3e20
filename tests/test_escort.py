"""The escort stage against hand-derived values: the funnel, the tolerances, both
PPC laws, one game-layer step of a defender off its edge (exact velocity and
error contraction), and the signs of the plan layer.

Every expected number is written out from the formulas in the comments (no call
to the code under test or to jaxherd.reference). Each layer is called eagerly on
a few small arrays: nothing is compiled for the whole step. The ablations of
``Config.ablate`` are each compiled (the two layers only) and compared with the
corrected controller on the same states.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxherd import escort, geometry
from jaxherd.types import ABLATIONS, Config, make_params

DT = 0.05


def test_funnel_hand_values():
    # rho(t) = (1 - K_inf) exp(-kappa t) + K_inf, rho_dot = -kappa (1 - K_inf) exp(-kappa t).
    # K_inf = 0.8, kappa = 1, t = 0.5: decay = 0.2 exp(-0.5) = 0.1213061.
    rho, rate = escort.funnel(jnp.float32(0.5), make_params(K_inf=0.8, kappa=1.0))
    assert float(rho) == pytest.approx(0.9213061, rel=1e-6)
    assert float(rate) == pytest.approx(-0.1213061, rel=1e-6)
    # kappa = 2, K_inf = 0.5, t = 0: rho = 1 (the funnel starts at full width), rate = -2 * 0.5.
    rho, rate = escort.funnel(jnp.float32(0.0), make_params(K_inf=0.5, kappa=2.0))
    assert float(rho) == pytest.approx(1.0, rel=1e-7) and float(rate) == pytest.approx(-1.0, rel=1e-7)
    # Far out it has shrunk to K_inf and stopped.
    rho, rate = escort.funnel(jnp.float32(50.0), make_params(K_inf=0.8, kappa=1.0))
    assert float(rho) == pytest.approx(0.8, rel=1e-6) and abs(float(rate)) < 1e-12


def test_tolerances_hand_values():
    # alpha_hat = 0.6: Psi_bar = acos(0.6), tan(Psi_bar) = 0.8 / 0.6 = 4/3 (cot would be 3/4).
    # l_a = 1.6, l_d = 0.8, cos e = 0.96:
    # F = (1.6 / 0.6) (0.96 - 0.6) / (1 - 0.6 * 0.96) = 0.96 / 0.424 = 2.2641509.
    ell_D, f_t, g_t = escort.tolerances(jnp.float32(1.6), jnp.float32(0.8), jnp.float32(0.96), 0.6, 0.25)
    F = 0.96 / 0.424
    assert float(ell_D) == pytest.approx(0.75 * F, rel=1e-6)  # l_D = (1 - K_delta) F
    assert float(f_t) == pytest.approx(0.25 * F, rel=1e-6)  # f-tilde = K_delta F
    assert float(g_t) == pytest.approx(2.4 * 4 / 3, rel=1e-6)  # g-tilde = (l_d + l_a) tan(Psi_bar) = 3.2
    # alpha_hat = 0.8: tan(acos 0.8) = 0.6 / 0.8 = 0.75; (0.5 + 1.5) * 0.75 = 1.5.
    assert float(escort.tolerances(1.5, 0.5, 0.9, 0.8, 0.5)[2]) == pytest.approx(1.5, rel=1e-6)


def test_tolerances_floor_below_alpha_hat():
    # cos e <= alpha_hat: cos e - alpha_hat is floored at FLOOR = 1e-3, so F stays positive.
    # l_a = 1, cos e = 0.5, alpha_hat = 0.6: F = (1 / 0.6) 1e-3 / (1 - 0.3) = 2.3809524e-3.
    ell_D, f_t, _ = escort.tolerances(jnp.float32(1.0), jnp.float32(0.5), jnp.float32(0.5), 0.6, 0.5)
    assert float(ell_D) == pytest.approx(0.5 * 1e-3 / 0.6 / 0.7, rel=1e-5)
    assert float(f_t) == float(ell_D)


@pytest.mark.parametrize("law, expect", [
    # r = e / s = 0.3 / 0.6 = 0.5, eps = atanh(0.5) = 0.5493061, s_dot = -0.2, K = 3:
    ("standard", 0.5 * -0.2 - 3 * 0.5493061 * 0.6),  # r s_dot - K eps s = -1.0887511
    ("inverse", 0.5 * -0.2 - 3 * 0.5493061 * 0.6 * 0.75),  # ... (1 - r^2) = -0.8415633
])
def test_ppc_rate_hand_values(law, expect):
    assert float(escort.ppc_rate(jnp.float32(0.3), jnp.float32(0.6), -0.2, 3.0, law)) == pytest.approx(
        expect, rel=1e-6)


def test_ppc_rate_clips_the_ratio():
    # e = 2 s: r is clipped at R_MAX = 0.999, atanh(0.999) = 3.8002012; s_dot = 0, K = 3, s = 1.
    assert float(escort.ppc_rate(jnp.float32(2.0), jnp.float32(1.0), 0.0, 3.0, "standard")) == pytest.approx(
        -3 * 3.8002012, rel=1e-5)  # float32 0.999 is 0.99900001: atanh moves by 2e-6
    # The inverse law's feedback vanishes there: -3 * 3.8002012 * (1 - 0.999^2) = -0.0227822.
    assert float(escort.ppc_rate(jnp.float32(-2.0), jnp.float32(1.0), 0.0, 3.0, "inverse")) == pytest.approx(
        3 * 3.8002012 * (1 - 0.999**2), rel=1e-3)  # 1 - r^2 cancels in float32


# One defender off its edge. Edge line y = 0 through B = 0, direction t = (1, 0), outward normal
# n = -T t = (0, -1): the attacker inside (y > 0), the defender outside.
# x_A = (0, 1.6), x_D = (0.7, -0.8): l_a = 1.6, l_d = 0.8, e_h = <x_D - x_A, t> = 0.7, rho = 2.5,
# cos e = (l_a + l_d) / rho = 0.96. The attacker moves at (0.4, -0.2), the fence at (0.1, -0.3)
# (v_Fc . n = 0.3), t = 0.5 s into the escort; l_D, g-tilde and f-tilde were 0.01, 0.02 and
# 0.005 smaller one period ago (rates 0.2, 0.4 and 0.1).
GAME = dict(alpha_hat=0.6, K_delta=0.5, K_inf=0.8, kappa=1.0, K_h=3.0, K_v=2.0, V_D=50.0)
X_A, X_D, B = np.array([0.0, 1.6]), np.array([[0.7, -0.8]]), np.zeros((1, 2))
T_EDGE, N_EDGE = np.array([[1.0, 0.0]]), np.array([[0.0, -1.0]])
XA_DOT, V_FC, TAU = np.array([0.4, -0.2]), np.array([0.1, -0.3]), 0.5
ELL_D = 0.5 * 0.96 / 0.424  # l_D = (1 - K_delta) F = 1.1320755
F_T = ELL_D  # K_delta = 1/2
G_T = 3.2  # (l_d + l_a) tan(acos 0.6)
ELL_DOT, G_DOT, F_DOT = 0.2, 0.4, 0.1
RHO, RHO_DOT = 0.2 * math.exp(-0.5) + 0.8, -0.2 * math.exp(-0.5)


def _ppc(e, s, s_dot, gain, inverse=False):
    r = e / s
    return r * s_dot - gain * math.atanh(r) * s * ((1 - r * r) if inverse else 1.0)


def _expected_corrected():
    """u = (e_h_dot + x_A_dot . t) t + (e_v_dot + l_D_dot + v_Fc . n) n (fixes 1-4),
    with the standard law; s_h = g-tilde rho, s_v = f-tilde rho."""
    s_h, sdot_h = G_T * RHO, G_DOT * RHO + G_T * RHO_DOT
    s_v, sdot_v = F_T * RHO, F_DOT * RHO + F_T * RHO_DOT
    eh_dot = _ppc(0.7, s_h, sdot_h, 3.0)
    ev_dot = _ppc(0.8 - ELL_D, s_v, sdot_v, 2.0)
    u_t = eh_dot + 0.4  # x_A_dot . t
    u_n = ev_dot + ELL_DOT + 0.3  # v_Fc . n
    return np.array([u_t, -u_n]), eh_dot, ev_dot, (s_h, sdot_h, s_v, sdot_v)


def _game(config, params=None):
    ev = geometry.edge_variables(jnp.asarray(X_A), jnp.asarray(X_D), jnp.asarray(B), jnp.asarray(T_EDGE),
                                 jnp.asarray(N_EDGE))
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return escort.game_layer(
        config, ev, f32(X_A), f32(X_A - DT * XA_DOT), f32(T_EDGE), f32(N_EDGE), f32(V_FC), f32(TAU),
        f32([ELL_D - 0.01]), f32([G_T - 0.02]), f32([F_T - 0.005]), jnp.asarray(True),
        params or make_params(**GAME))


def test_the_constructed_edge_variables():
    ev = geometry.edge_variables(jnp.asarray(X_A), jnp.asarray(X_D), jnp.asarray(B), jnp.asarray(T_EDGE),
                                 jnp.asarray(N_EDGE))
    for name, value in dict(l_a=1.6, l_d=0.8, e_h=0.7, rho=2.5).items():
        assert float(ev[name][0]) == pytest.approx(value, rel=1e-6), name


def test_game_layer_corrected_hand_velocity():
    u, ell_D, g_t, f_t = _game(Config(dt=DT))
    assert float(ell_D[0]) == pytest.approx(ELL_D, rel=1e-6)
    assert float(g_t[0]) == pytest.approx(G_T, rel=1e-6) and float(f_t[0]) == pytest.approx(F_T, rel=1e-6)
    want = _expected_corrected()[0]
    np.testing.assert_allclose(np.asarray(u[0]), want, rtol=1e-4, atol=1e-4)


def test_game_layer_step_contracts_both_errors():
    """One period of the corrected control, the attacker and the fence moving on: each error
    moves by dt times its desired rate, and its ratio to the funnel shrinks."""
    u = np.asarray(_game(Config(dt=DT))[0], np.float64)
    _, eh_dot, ev_dot, (s_h, sdot_h, s_v, sdot_v) = _expected_corrected()
    x_D1, x_A1, B1 = X_D + DT * u, X_A + DT * XA_DOT, B + DT * V_FC
    e_h1 = float((x_D1 - x_A1)[0] @ T_EDGE[0])
    l_d1 = float((x_D1 - B1)[0] @ N_EDGE[0])
    e_v1 = l_d1 - (ELL_D + DT * ELL_DOT)  # against l_D carried on at its rate
    assert e_h1 == pytest.approx(0.7 + DT * eh_dot, abs=1e-5)
    assert e_v1 == pytest.approx(0.8 - ELL_D + DT * ev_dot, abs=1e-5)
    assert abs(e_h1) / (s_h + DT * sdot_h) < 0.95 * 0.7 / s_h
    assert abs(e_v1) / (s_v + DT * sdot_v) < 0.95 * abs(0.8 - ELL_D) / s_v


def test_game_layer_printed_hand_velocity():
    """The print: e_h = <x_A - x_D, t>, the vertical channel along T t (= -n), feed-forward
    -l_D_dot, no fence-velocity term, the inverse law."""
    u = _game(Config(dt=DT, controller="printed"))[0]
    s_h, sdot_h = G_T * RHO, G_DOT * RHO + G_T * RHO_DOT
    s_v, sdot_v = F_T * RHO, F_DOT * RHO + F_T * RHO_DOT
    g_h = _ppc(-0.7, s_h, sdot_h, 3.0, inverse=True) + 0.4
    g_v = _ppc(0.8 - ELL_D, s_v, sdot_v, 2.0, inverse=True) - ELL_DOT
    np.testing.assert_allclose(np.asarray(u[0]), [g_h, g_v], rtol=1e-4, atol=1e-4)


def test_game_layer_saturates_at_V_D():
    u = _game(Config(dt=DT), make_params(**{**GAME, "V_D": 0.5}))[0]
    want = _expected_corrected()[0]
    np.testing.assert_allclose(np.asarray(u[0]), 0.5 * want / np.linalg.norm(want), rtol=1e-4)


# Plan layer: three defenders, no obstacles, V_B large enough not to saturate.
PLAN_X_D = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 2.0]])
PLAN_X_P, PLAN_X_T = np.array([1.0, -1.0]), np.array([4.0, 3.0])


def _plan(controller="corrected", V_B=100.0, **over):
    p = make_params(**over)
    return np.asarray(escort.plan_layer(
        Config(controller=controller), jnp.asarray(PLAN_X_D, jnp.float32), jnp.zeros((3, 0)),
        jnp.zeros((3, 0, 2)), jnp.float32(V_B), jnp.asarray(PLAN_X_P, jnp.float32),
        jnp.asarray(PLAN_X_T, jnp.float32), p))


def test_plan_layer_hand_value():
    # sum_i K_Ta (x_T - x_D_i) = 0.1 (3 (4, 3) - (3, 2)) = (0.9, 0.7).
    # sum_i K_Pr (x_D_i - x_P) / d_i^4: (-1, 1)/4 + (1, 1)/4 + (0, 3)/81 = (0, 0.5370370); x K_Pr = 2.
    np.testing.assert_allclose(_plan(K_Ta=0.1, K_Pr=2.0), [0.9, 0.7 + 2 * (0.5 + 3 / 81)], rtol=1e-6)
    # Saturated at V_B, same direction.
    v = _plan(V_B=0.5, K_Ta=0.1, K_Pr=2.0)
    want = np.array([0.9, 0.7 + 2 * (0.5 + 3 / 81)])
    np.testing.assert_allclose(v, 0.5 * want / np.linalg.norm(want), rtol=1e-6)


def test_plan_layer_attracts_to_the_safe_area_and_repels_from_the_protected_area():
    centroid = PLAN_X_D.mean(axis=0)
    to_safe = _plan(K_Pr=0.0, K_Ta=0.1)
    heading = (PLAN_X_T - centroid) / np.linalg.norm(PLAN_X_T - centroid)
    assert to_safe @ heading > 0.99 * np.linalg.norm(to_safe)
    away = _plan(K_Ta=0.0, K_Pr=2.0)
    assert away @ (centroid - PLAN_X_P) > 0 and away[1] == pytest.approx(2 * (0.5 + 3 / 81), rel=1e-6)
    # The print's attractive U_Pr = -K / (2 d^2) pulls the fence towards the protected area.
    toward = _plan("printed", K_Ta=0.0, K_Pr=2.0)
    np.testing.assert_allclose(toward, -away, rtol=1e-6)


def _layers(config, x_D, params):
    """The game layer (constructed state above, the defender at ``x_D``) and the plan layer."""
    ev = geometry.edge_variables(jnp.asarray(X_A, jnp.float32), x_D, jnp.zeros((1, 2)),
                                 jnp.asarray(T_EDGE, jnp.float32), jnp.asarray(N_EDGE, jnp.float32))
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    u = escort.game_layer(
        config, ev, f32(X_A), f32(X_A - DT * XA_DOT), f32(T_EDGE), f32(N_EDGE), f32(V_FC), f32(TAU),
        f32([ELL_D - 0.01]), f32([G_T - 0.02]), f32([F_T - 0.005]), jnp.asarray(True), params)[0]
    v = escort.plan_layer(config, f32(PLAN_X_D), jnp.zeros((3, 0)), jnp.zeros((3, 0, 2)), jnp.float32(100.0),
                          f32(PLAN_X_P), f32(PLAN_X_T), params)
    return u[0], v


_layers_jit = jax.jit(_layers, static_argnums=0)


@pytest.fixture(scope="module")
def corrected_layers():
    p = make_params(**GAME, K_Ta=0.1, K_Pr=2.0)
    out = {}
    for name, x_D in (("off_edge", X_D), ("inside", np.array([[0.7, 0.3]]))):  # inside: l_d = -0.3
        out[name] = [np.asarray(a) for a in _layers_jit(Config(dt=DT), jnp.asarray(x_D, jnp.float32), p)]
    return p, out


@pytest.mark.parametrize("ablate", ABLATIONS)
def test_each_ablation_compiles_and_removes_its_correction(ablate, corrected_layers):
    """Every variant jit-compiles; on the constructed states it differs from the corrected
    controller exactly where its correction acts (hand differences for the linear ones)."""
    p, base = corrected_layers
    state = "inside" if ablate == "signed_distances" else "off_edge"
    x_D = jnp.asarray(X_D if state == "off_edge" else [[0.7, 0.3]], jnp.float32)
    u, v = (np.asarray(a) for a in _layers_jit(Config(dt=DT, ablate=ablate), x_D, p))
    u0, v0 = base[state]
    if ablate == "protected_sign":
        np.testing.assert_array_equal(u, u0)
        # The protected-area force (0, 2 * 0.5370370) flips: the fence velocity drops by twice it.
        np.testing.assert_allclose(v0 - v, [0.0, 4 * (0.5 + 3 / 81)], rtol=1e-5, atol=1e-6)
        return
    np.testing.assert_array_equal(v, v0)
    assert np.abs(u - u0).max() > 0.05
    g_n = -u0[1]  # u0 = g_h t + g_n n with t = (1, 0), n = (0, -1)
    expected_shift = dict(fence_ff=[0.0, 0.3], ellD_sign=[0.0, 2 * ELL_DOT], gv_axis=[0.0, 2 * g_n])
    if ablate in expected_shift:  # u - u0 = -(change of g_n) n, or g_n (T t - n) = 2 g_n (0, 1)
        np.testing.assert_allclose(u - u0, expected_shift[ablate], atol=1e-5)
    if ablate == "e_h_sign":
        assert u[1] == u0[1] and u[0] > u0[0]  # pushed further off along t instead of back
    if ablate == "ppc_law":
        s_h, sdot_h = G_T * RHO, G_DOT * RHO + G_T * RHO_DOT
        assert u[0] == pytest.approx(_ppc(0.7, s_h, sdot_h, 3.0, inverse=True) + 0.4, abs=1e-4)


def test_ablate_is_checked():
    with pytest.raises(ValueError, match="ablate must be one of"):
        Config(ablate="tan_cot")
    with pytest.raises(ValueError, match="with the corrected controller"):
        Config(controller="printed", ablate="fence_ff")
