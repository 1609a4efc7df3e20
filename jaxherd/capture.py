"""Capture stage: pursuit-circle events, formation targets, assignment and
potential-field tracking (Section IV-A)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxherd import assignment, geometry, numerics, world
from jaxherd.types import Config

CROSSING_PENALTY = 1.0  # [s] of travel time charged per pair of crossing paths


def assign(config: Config, x_D, targets, V_D):
    """Formation slot of every defender ``[N]`` (exact or Hungarian, per config)."""
    if config.exact_assignment:
        return assignment.assign_exact(x_D, targets, V_D, CROSSING_PENALTY)
    return assignment.assign_hungarian(x_D, targets, V_D)


def tracking_control(x_D, targets_of_defender, obs_dist, obs_unit, params):
    """APF tracking (eq. F_cap): attraction, obstacle and inter-defender repulsion,
    saturated at V_D.

    Args:
      x_D: defenders ``[N, 2]``.
      targets_of_defender: each defender's own target ``[N, 2]``.
      obs_dist, obs_unit: the defenders' obstacle geometry ``[N, M]``, ``[N, M, 2]``
        (:func:`jaxherd.world.agent_geometry`).

    Returns:
      ``u [N, 2]``.
    """
    p = params
    f_att = p.K_a * (targets_of_defender - x_D)
    f_obs = world.repulsion(obs_dist, obs_unit, p.K_r, p.Gamma_cap)
    diff = x_D[:, None, :] - x_D[None, :, :]
    n = x_D.shape[0]
    off_diag = ~jnp.eye(n, dtype=bool)
    rho = numerics.safe_norm(diff)
    inv = numerics.safe_div(1.0, rho, fallback=0.0)
    active = off_diag & (rho < p.Gamma_int)
    f_int = jnp.sum(jnp.where(active, p.K_int * (inv - 1.0 / p.Gamma_int), 0.0)[..., None] * diff, axis=1)
    return numerics.saturate(f_att + f_obs + f_int, p.V_D)


def capture_complete(x_A, x_D, slot, r_pc, eps_D, eps_B, params, n: int):
    """The test of docs/controller.md: every defender within ``capture_tol`` of its target,
    the attacker inside the fence and every J (with alpha_V) positive."""
    targets = geometry.formation_targets(r_pc, eps_D, n)
    near = jnp.all(numerics.safe_norm(x_D - targets[slot]) < params.capture_tol)
    B = geometry.beacons(r_pc, eps_B, n)
    t, n_out = geometry.edge_frames(n, x_D.dtype)
    inside = geometry.polygon_inner_distance(x_A, B, n_out) > 0
    ev = geometry.edge_variables(x_A, x_D, B[slot], t[slot], n_out[slot])
    alpha = params.V_A / params.V_D
    J = geometry.judgment_positions(ev["l_a"], ev["l_d"], ev["rho"], alpha)
    wins = jnp.all((J > 0) & (ev["l_a"] > 0) & (ev["l_d"] > 0))
    return near & inside & wins


def pursuit_event(x_A, r_pc, eps_P) -> jax.Array:
    """Event trigger: the attacker has reached the pursuit-circle boundary."""
    return numerics.safe_norm(x_A - r_pc) >= eps_P
