"""Capture stage: pursuit-circle events, formation targets, assignment and
potential-field tracking (Section IV-A)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import custom_batching

from jaxherd import assignment, geometry, numerics, world
from jaxherd.types import Config

CROSSING_PENALTY = 1.0  # [s] of travel time charged per pair of crossing paths

REASSIGN_LANES = 4
"""Episodes of a vmapped batch whose assignments :func:`reassign` computes together, as
many rounds as the batch has events (a pursuit-circle event fires in a few of a batch's
lanes a period; every lane evaluating the N! permutations each period cost most of the
capture step at N = 5 and 6, docs/performance.md)."""


def assign(config: Config, x_D, targets, V_D):
    """Formation slot of every defender ``[N]`` (exact or Hungarian, per config)."""
    if config.exact_assignment:
        return assignment.assign_exact(x_D, targets, V_D, CROSSING_PENALTY)
    return assignment.assign_hungarian(x_D, targets, V_D)


def reassign(config: Config, event, x_D, targets, V_D, slot):
    """:func:`assign` where ``event``, else ``slot``: the slot of every defender ``[N]``.

    One episode's value is ``jnp.where(event, assign(...), slot)``. Under ``vmap`` the
    assignment is computed only for the lanes whose event fired, gathered
    :data:`REASSIGN_LANES` at a time and scattered back: the same function of the same
    inputs, so the same slots, at the cost of the events rather than of every lane.

    Args:
      event: bool, the pursuit-circle event fired this period.
      x_D: defenders ``[N, 2]``; targets: formation targets ``[N, 2]``; V_D: defender speed.
      slot: the current slots ``[N]`` int32.

    Returns:
      ``slot [N]`` int32: defender i goes to target ``slot[i]``.
    """
    def assign_one(x_D, targets, V_D):
        return assign(config, x_D, targets, V_D)

    @custom_batching.custom_vmap
    def pick(event, x_D, targets, V_D, slot):
        return jnp.where(event, assign_one(x_D, targets, V_D), slot)

    @pick.def_vmap
    def _gathered(lanes, batched, event, x_D, targets, V_D, slot):
        event, x_D, targets, V_D, slot = (
            a if b else jnp.broadcast_to(a, (lanes,) + jnp.shape(a))
            for a, b in zip((event, x_D, targets, V_D, slot), batched, strict=True))
        width = min(REASSIGN_LANES, lanes)

        def body(carry):
            pending, slot = carry
            (lane,) = jnp.nonzero(pending, size=width, fill_value=lanes)  # lanes: none (dropped)
            take = jnp.minimum(lane, lanes - 1)
            new = jax.vmap(assign_one)(x_D[take], targets[take], V_D[take])
            return pending.at[lane].set(False, mode="drop"), slot.at[lane].set(new, mode="drop")

        return jax.lax.while_loop(lambda c: jnp.any(c[0]), body, (event, slot))[1], True

    return pick(event, x_D, targets, V_D, slot)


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
