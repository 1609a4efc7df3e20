"""Formation design (Theorem 2, Appendix B) and the beacon speed bound (Theorem 3).

Written in jnp so that the design is jittable, vmappable and differentiable in
alpha_hat, K_p and eps_P. As docs/controller.md reads Theorem 2, the design ratio alpha_hat is used
everywhere in Theorem 2, and eps_B is the fence *circumradius*
(eps_D - l_Xi_min) / cos(lambda/2), not the printed min f.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxherd import constants, numerics


class Design(NamedTuple):
    """The formation a design parameter set implies."""

    Psi: jax.Array  # asin(alpha_hat)
    wide: jax.Array  # bool: Psi > lambda/2 (the first case of eps_D)
    eps_D: jax.Array  # formation-target radius
    chi: jax.Array  # cos(eta*) before clipping
    eta_star: jax.Array  # interior stationary point of f, clipped into [0, pi]
    eta_star_used: jax.Array  # bool: chi <= 1 and eta* in [0, lambda/2]
    l_xi_min: jax.Array  # smallest admissible target-to-edge distance
    eps_B: jax.Array  # fence circumradius
    V_B: jax.Array  # Theorem 3 beacon speed bound (<= 0: no guarantee)


def f_eta(eta, eps_D, eps_P, alpha_hat):
    """f(eta): the largest admissible defender-to-edge distance (Appendix B).

    The attacker sits on the pursuit circle at angle eta from the sector bisector.
    """
    k = 1.0 - alpha_hat**2
    rho = numerics.safe_sqrt(eps_P**2 + eps_D**2 - 2.0 * eps_P * eps_D * jnp.cos(eta))
    return (eps_D - eps_P * jnp.cos(eta) - alpha_hat * rho) / k


def eps_D_of(alpha_hat, K_p, eps_P, n: int):
    """Formation radius eps_D (Theorem 2, both cases) and whether Psi > lambda/2."""
    half = jnp.pi / n
    Psi = jnp.arcsin(jnp.clip(alpha_hat, -1.0 + 1e-7, 1.0 - 1e-7))
    root = numerics.safe_sqrt(1.0 - alpha_hat**2)
    inv_root = numerics.safe_div(1.0, root, fallback=0.0)
    wide = Psi > half
    eps_wide = K_p * eps_P * (jnp.sin(half) * alpha_hat * inv_root + jnp.cos(half))
    eps_narrow = K_p * eps_P * inv_root
    return jnp.where(wide, eps_wide, eps_narrow), Psi, wide


def beacon_speed_bound(alpha_hat, V_A, V_D):
    """Theorem 3: V_B = min((alpha_hat V_D - V_A) / (1 + alpha_hat), V_A)
    (:func:`jaxherd.constants.beacon_speed_bound` in jnp)."""
    return constants.beacon_speed_bound(alpha_hat, V_A, V_D, jnp)


def design(alpha_hat, K_p, eps_P, V_A, V_D, n: int) -> Design:
    """The full design of Theorems 2 and 3.

    Args:
      alpha_hat: design speed ratio in (V_A / V_D, 1).
      K_p: zoom factor > 1.
      eps_P: pursuit-circle radius > 0.
      V_A, V_D: speed bounds.
      n: number of defenders (static).

    Returns:
      A :class:`Design`. Table I gives eps_D 1.3159, l_xi_min 0.4935,
      eps_B 1.6449 and V_B 0.4545.
    """
    half = jnp.pi / n
    eps_D, Psi, wide = eps_D_of(alpha_hat, K_p, eps_P, n)
    chi = (eps_P**2 + (1.0 - alpha_hat**2) * eps_D**2) / (2.0 * eps_P * eps_D)
    eta_star = numerics.safe_arccos(chi)
    eta_star_used = (chi <= 1.0) & (eta_star <= half)
    f_ends = jnp.minimum(f_eta(0.0, eps_D, eps_P, alpha_hat), f_eta(half, eps_D, eps_P, alpha_hat))
    f_star = f_eta(eta_star, eps_D, eps_P, alpha_hat)
    l_xi_min = jnp.where(eta_star_used, jnp.minimum(f_ends, f_star), f_ends)
    eps_B = (eps_D - l_xi_min) / jnp.cos(half)
    V_B = beacon_speed_bound(alpha_hat, V_A, V_D)
    return Design(Psi, wide, eps_D, chi, eta_star, eta_star_used, l_xi_min, eps_B, V_B)


def design_report(N: int = 3, alpha_hat=0.65, K_p=2.0, eps_P=0.5, V_A=1.2, V_D=3.0) -> dict:
    """The design as plain floats, the way ``jaxherd design`` prints it.

    Returns:
      dict with ``Psi``, ``case`` (``"Psi > lambda/2"`` or ``"Psi <= lambda/2"``),
      ``eps_D``, ``chi``, ``eta_star``, ``eta_star_used``, ``l_xi_min``, ``eps_B``,
      ``V_B``, ``alpha_V`` and ``guarantee`` (alpha_hat in (alpha_V, 1)).
    """
    d = design(jnp.float32(alpha_hat), jnp.float32(K_p), jnp.float32(eps_P),
               jnp.float32(V_A), jnp.float32(V_D), N)
    return dict(
        N=N, alpha_hat=float(alpha_hat), K_p=float(K_p), eps_P=float(eps_P),
        V_A=float(V_A), V_D=float(V_D), alpha_V=float(V_A) / float(V_D),
        Psi=float(d.Psi), case="Psi > lambda/2" if bool(d.wide) else "Psi <= lambda/2",
        eps_D=float(d.eps_D), chi=float(d.chi), eta_star=float(d.eta_star),
        eta_star_used=bool(d.eta_star_used), l_xi_min=float(d.l_xi_min),
        eps_B=float(d.eps_B), V_B=float(d.V_B),
        guarantee=bool(float(V_A) / float(V_D) < float(alpha_hat) < 1.0),
    )
