"""The dual-stage safe-herding controller (the paper's, docs/controller.md) behind the protocol.

Capture (Section IV-A): an event-triggered pursuit circle, the formation of
Theorem 2 around it, assignment and potential-field tracking. Escort (IV-B): a
regular N-gon fence of beacons translating at the plan layer's velocity v_Fc
while each defender plays a prescribed-performance 1-vs-1 game on its edge.

It declares its fence as the containment set, the edge each defender guards
(``slot``), its phase (escorting) and the judgment functions J (alpha_V) and J-hat
(alpha-hat) and the pursuit-circle events as diagnostics. Its variants are the
world's ``Config.controller`` (``"dual_stage"`` or ``"corrected"``: fixes 1-6;
``"printed"``: the game and plan layers as printed), ``ppc_law``, ``assignment``
and ``ablate``; its parameters keep their names in :class:`jaxherd.types.Params`
(``alpha_hat``, ``K_p``, ``eps_P``, the gains). It draws nothing at random.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxherd import capture, design, escort, geometry, mismatch
from jaxherd.controllers.protocol import Controller, Observation, Report
from jaxherd.types import CAPTURE, ESCORT, Config, Params


class DualStageState(NamedTuple):
    """What the dual-stage controller carries from one period to the next."""

    stage: jax.Array  # int32, CAPTURE or ESCORT
    r_pc: jax.Array  # [2] pursuit-circle centre
    slot: jax.Array  # [N] int32, defender i's formation target / fence edge
    c_F: jax.Array  # [2] fence centre (escort)
    esc_steps: jax.Array  # int32, escort control periods so far
    xA_prev: jax.Array  # [2] attacker position one period ago (finite differences)
    ellD_prev: jax.Array  # [N] l_D one period ago
    g_prev: jax.Array  # [N] g-tilde one period ago
    f_prev: jax.Array  # [N] f-tilde one period ago
    x_hat: jax.Array | None = None  # [2] the estimator's attacker position (Config.estimator), else None
    v_hat: jax.Array | None = None  # [2] ... and velocity


def beacon_speed_mps(params: Params, V_B_theory):
    """The beacon's speed in m/s: ``beacon_speed_abs`` if positive, else the fraction
    ``beacon_speed`` of the Theorem-3 bound (floored at 0: no bound, no motion).

    The parameter ``beacon_speed`` (and the table column) is that fraction, not m/s;
    the speed in m/s is the table's ``V_beacon``."""
    frac = params.beacon_speed * jnp.maximum(V_B_theory, 0.0)
    return jnp.where(params.beacon_speed_abs > 0, params.beacon_speed_abs, frac)


def init(key, obs: Observation, params: Params, config: Config) -> DualStageState:
    """The state at t = 0: the first pursuit circle is centred on the attacker and the
    defenders are assigned to its formation."""
    n = config.N
    dtype = obs.x_D.dtype
    x_A = obs.x_A
    dsn = design.design(params.alpha_hat, params.K_p, params.eps_P, params.V_A, params.V_D, n)
    targets = geometry.formation_targets(x_A, dsn.eps_D, n)
    return DualStageState(
        stage=jnp.asarray(CAPTURE, jnp.int32), r_pc=x_A,
        slot=capture.assign(config, obs.x_D, targets, params.V_D), c_F=x_A,
        esc_steps=jnp.zeros((), jnp.int32), xA_prev=x_A, ellD_prev=jnp.zeros(n, dtype),
        g_prev=jnp.zeros(n, dtype), f_prev=jnp.zeros(n, dtype),
        **({"x_hat": x_A, "v_hat": jnp.zeros_like(x_A)} if config.estimator == "alpha_beta" else {}))


def act(key, obs: Observation, cs: DualStageState, params: Params, config: Config,
        escort_only: bool = False, escort_law=None):
    """One control period of the dual-stage controller.

    ``escort_only`` (static) leaves out the capture stage's work (event test,
    assignment, capture-complete test, tracking), for a state in the escort
    stage: the same controller at about half the cost, equal to the whole step
    up to rounding in the last bits (XLA fuses the two programs differently).

    ``escort_law`` (static) replaces the game layer in the escort:
    ``escort_law(obs, vertices [N, 2], slot [N], v_Fc [2], params) -> u_D [N, 2]``,
    given the fence's vertices and velocity this period (``formation_only``). The
    game layer is then not computed, and its memory (``ellD_prev``, ``g_prev``,
    ``f_prev``) stays as it was; None: the games.

    Returns:
      ``(u_D [N, 2], next state, report)``.
    """
    p = params
    n, dt = config.N, config.dt
    dtype = obs.x_D.dtype
    dsn = design.design(p.alpha_hat, p.K_p, p.eps_P, p.V_A, p.V_D, n)
    V_B = beacon_speed_mps(p, dsn.V_B)
    alpha = p.V_A / p.V_D
    x_A, x_D = obs.x_A, obs.x_D
    dist_D, unit_D = obs.obs_dist, obs.obs_unit
    x_hat, v_hat = cs.x_hat, cs.v_hat
    if config.estimator == "alpha_beta":  # the filtered position replaces the measured one
        x_hat, v_hat = mismatch.alpha_beta(x_hat, v_hat, x_A, dt, p.ab_alpha, p.ab_beta)
        x_A = x_hat

    if escort_only:
        event = jnp.asarray(False)
        r_pc, slot, c_F = cs.r_pc, cs.slot, cs.c_F
        escorting = jnp.asarray(True)
    else:
        # Capture stage: pursuit-circle event, then reassignment to the new targets.
        capturing = cs.stage == CAPTURE
        event = capturing & capture.pursuit_event(x_A, cs.r_pc, p.eps_P)
        r_pc = jnp.where(event, x_A, cs.r_pc)
        targets = geometry.formation_targets(r_pc, dsn.eps_D, n)
        slot = capture.reassign(config, event, x_D, targets, p.V_D, cs.slot)
        done_capture = capturing & capture.capture_complete(
            x_A, x_D, slot, r_pc, dsn.eps_D, dsn.eps_B, p, n)
        escorting = ~capturing | done_capture
        c_F = jnp.where(done_capture, r_pc, cs.c_F)
    stage = jnp.where(escorting, ESCORT, CAPTURE).astype(jnp.int32)

    # Escort stage: fence geometry shared by the game layer and J.
    offsets = geometry.beacon_offsets(dsn.eps_B, n, dtype)
    B = c_F + offsets
    t_all, n_all = geometry.edge_frames(n, dtype)
    B_e, t_e, n_e = B[slot], t_all[slot], n_all[slot]
    ev = geometry.edge_variables(x_A, x_D, B_e, t_e, n_e)
    v_Fc = escort.plan_layer(config, x_D, dist_D, unit_D, V_B, obs.x_P, obs.x_T, p)
    u_D = None
    if escort_law is None:
        u_D, ell_D, g_t, f_t = escort.game_layer(
            config, ev, x_A, cs.xA_prev, t_e, n_e, v_Fc,
            cs.esc_steps.astype(dtype) * dt, cs.ellD_prev, cs.g_prev, cs.f_prev,
            cs.esc_steps > 0, p, v_hat)
    else:
        ell_D, g_t, f_t = cs.ellD_prev, cs.g_prev, cs.f_prev
    if not escort_only:
        u_cap = capture.tracking_control(x_D, targets[slot], dist_D, unit_D, p)
        u_D = u_cap if u_D is None else jnp.where(escorting, u_D, u_cap)
        v_Fc = jnp.where(escorting, v_Fc, 0.0)
    if escort_law is not None:  # last, from the v_Fc reported: this order keeps formation_only's bits
        u_law = escort_law(obs, B, slot, v_Fc, p)
        u_D = u_law if u_D is None else jnp.where(escorting, u_law, u_D)

    J = geometry.judgment_positions(ev["l_a"], ev["l_d"], ev["rho"], alpha)
    J_hat = geometry.judgment_positions(ev["l_a"], ev["l_d"], ev["rho"], p.alpha_hat)
    new = DualStageState(
        stage=stage, r_pc=r_pc, slot=slot, c_F=c_F + dt * v_Fc,
        esc_steps=cs.esc_steps + escorting.astype(jnp.int32),
        xA_prev=x_A, ellD_prev=ell_D, g_prev=g_t, f_prev=f_t, x_hat=x_hat, v_hat=v_hat)
    report = Report(set_centre=c_F, set_offsets=offsets, set_normals=n_all, set_velocity=v_Fc,
                    guards=slot, escorting=escorting, J=J, J_hat=J_hat, events=event.astype(jnp.int32))
    return u_D, new, report


def act_escort(key, obs: Observation, cs: DualStageState, params: Params, config: Config,
               escort_law=None):
    """:func:`act` for a state in the escort stage (``escort_only``)."""
    return act(key, obs, cs, params, config, escort_only=True, escort_law=escort_law)


DUAL_STAGE = Controller(
    name="dual_stage", init=init, act=act, act_escort=act_escort,
    declares=frozenset({"set", "guards", "phase", "J", "events"}),
    source="jaxherd.controllers.dual_stage")
"""The dual-stage controller (registered as ``dual_stage``; ``corrected`` and ``printed`` alias it)."""
