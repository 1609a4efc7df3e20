"""``formation_only``: the dual-stage controller (:mod:`jaxherd.controllers.dual_stage`) with
its escort game layer replaced by edge-point tracking
(:func:`jaxherd.controllers.baselines.edge_point_tracking`): the same capture, the same
fence moved by the same plan layer, and each defender tracking the point of its own edge
nearest the attacker instead of playing the 1-vs-1 prescribed-performance game. What it
measures is what those games buy.

It declares what the dual-stage controller declares (the fence as its containment set,
the guards, the phase, J and the pursuit-circle events), and shares its state and its
parameters (``alpha_hat``, ``K_p``, the gains ...); its own are ``formation_only.gain``
K [1/s] and ``formation_only.standoff`` s [m]. It draws nothing. Each period is the
dual-stage period with its game layer left out (``dual_stage.act``'s ``escort_law``):
it costs a dual-stage period less the games, plus the tracking.
"""

from __future__ import annotations

from jaxherd.controllers import baselines, dual_stage
from jaxherd.controllers.protocol import Controller, Observation

DEFAULTS = {"gain": 4.0, "standoff": 0.0}
RANGES = {"gain": (0.0, float("inf"), False, False), "standoff": (0.0, float("inf"), True, False)}


def _track_edges(obs: Observation, vertices, slot, v_F, params):
    """The escort command: each defender tracks its edge point (``dual_stage.act``'s ``escort_law``)."""
    c = params.ctrl
    return baselines.edge_point_tracking(obs.x_A, obs.x_D, vertices, slot, v_F, params.V_D,
                                         c["gain"], c["standoff"])


def act(key, obs: Observation, cs, params, config):
    """One period: :func:`jaxherd.controllers.dual_stage.act` with edge tracking for the games."""
    return dual_stage.act(key, obs, cs, params, config, escort_law=_track_edges)


def act_escort(key, obs: Observation, cs, params, config):
    """:func:`act` for a state in the escort stage (:func:`jaxherd.controllers.dual_stage.act_escort`)."""
    return dual_stage.act_escort(key, obs, cs, params, config, escort_law=_track_edges)


FORMATION_ONLY = Controller(
    name="formation_only", init=dual_stage.init, act=act, act_escort=act_escort,
    declares=dual_stage.DUAL_STAGE.declares, params=DEFAULTS, ranges=RANGES,
    source="jaxherd.controllers.formation_only")
