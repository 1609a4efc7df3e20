"""The no-contact safety filter of a worst-case attacker (``AttackConfig.no_contact``).

An attacker that rams a defender ends its episode in contact, a defender win:
a search over such attackers mostly measures how soon they run into the
robots that herd them. Under the filter the attacker never closes on a
defender: its commanded velocity is projected onto the set where its own
velocity component toward every *near* defender is <= 0, and onto the speed
disc ``|u| <= V_A``.

Near is within ``agent_radius + (V_A + V_D) dt`` at the start of the period
(the issue's ``agent_radius + V_A dt`` covers a standing defender only; this
is the farthest a defender can be and still meet the attacker within the
period). "Toward" is read on two lines per near defender: the line to it now
(``x_D - x_A``) and the line to where its velocity of the period ``u_D``
takes it by the period's end (``x_D + dt u_D - x_A``). That is exact: with
``d(s) = x_A(s) - x_D(s) = d0 + s dt (u - u_D)`` the relative position at
fraction ``s`` of the period,
``u . d(s) = (1 - s) u . d0 + s u . (d0 - dt u_D) + s dt |u|^2``, so a
velocity with no component toward either line has none toward the defender
at any instant of the period, the contact instant included (where the line
has turned with the defender's motion). The defenders' velocities of the
period are computed inside the step after the attacker's input arrives, so
the filter runs inside the step (:func:`jaxherd.sim.step_frame`'s
``u_A_filter``), after the controller and before the integration.

The set is a cone (half-planes through the origin) cut by a disc centred on
the origin, so it always holds ``u = 0``, and the projection is
closed-form: onto a 2-D polyhedral cone it is the velocity itself, its
projection onto one boundary line, or the origin, whichever is feasible and
nearest; onto the cone and the disc it is that point radially clipped at
V_A. Keeping the swept gap open against the defenders' motion is not
attempted: they are faster (V_D > V_A), so it is often infeasible; a
defender can still run into a filtered attacker, and the step's
``contact_speed_A`` / ``contact_speed_D`` say who closed the gap.

The selection is branch-free (``argmin`` over the candidates, a gather), so
the filter is piecewise linear in the commanded velocity and its gradient is
finite everywhere (a subgradient where the active set changes). Directions
and norms go through :func:`jaxherd.numerics.unit_vector` and
:func:`jaxherd.numerics.saturate`: nothing is divided by a vanishing length.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxherd import numerics
from jaxherd.types import Params

FEASIBLE_TOL = 1e-5
"""Rounding allowed on a constraint when a candidate is tested, as a fraction of V_A."""
INFEASIBLE = 1e9
"""Cost given to an infeasible candidate (finite: no inf in the selection)."""


def near_defenders(x_A, x_D, v_D, params: Params, dt):
    """The constraints of one period: ``(near [2N] bool, toward [2N, 2])``.

    Each defender gives two: the unit vector from the attacker toward it now
    and toward where its velocity of the period ``v_D`` takes it by the
    period's end; both are on while it is near now.
    """
    rel = jnp.concatenate([x_D - x_A, x_D + dt * v_D - x_A])
    reach = params.agent_radius + (params.V_A + params.V_D) * dt
    near = numerics.safe_norm(x_D - x_A) < reach
    return jnp.concatenate([near, near]), numerics.unit_vector(rel)


def no_contact(u, x_A, x_D, v_D, params: Params, dt):
    """Project the attacker's velocity ``u [2]`` onto the no-contact set (see the module).

    Args:
      u: commanded velocity ``[2]``.
      x_A, x_D: attacker ``[2]`` and defender ``[N, 2]`` positions at the start of the period.
      v_D: the defenders' velocities of the period ``[N, 2]``.
      params: the design (``agent_radius``, ``V_A``, ``V_D``).
      dt: the control period [s].

    Returns:
      ``[2]``: the nearest velocity to ``u`` with ``|v| <= V_A`` and no
      component toward a near defender at any instant of the period (to
      :data:`FEASIBLE_TOL` V_A).
    """
    near, toward = near_defenders(x_A, x_D, v_D, params, dt)
    on_line = u - (toward @ u)[:, None] * toward  # [2N, 2] u projected onto each boundary line
    candidates = jnp.concatenate([u[None], on_line, jnp.zeros_like(u)[None]])  # [2N + 2, 2]
    closing = candidates @ toward.T  # [2N + 2, 2N] each candidate's speed toward each constraint
    tol = FEASIBLE_TOL * params.V_A
    feasible = jnp.all(~near | (closing <= tol), axis=1)
    # A boundary line is a candidate only for a constraint that is on.
    feasible = feasible & jnp.concatenate([jnp.ones(1, bool), near, jnp.ones(1, bool)])
    cost = jnp.where(feasible, jnp.sum((candidates - u) ** 2, axis=1), INFEASIBLE)
    return numerics.saturate(candidates[jnp.argmin(cost)], params.V_A)
