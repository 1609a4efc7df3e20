"""The names and numbers every layer shares, without JAX: outcome, strategy and
obstacle-kind names and codes, the parameters' names and defaults, and the
Theorem 3 beacon speed bound.

:mod:`jaxherd.types` re-exports them beside the structures they index; the
statistics and plots of a finished sweep (:mod:`jaxherd.stats`,
:mod:`jaxherd.plots`) import them from here, so drawing a heatmap loads
neither JAX nor optax.
"""

from __future__ import annotations

import numpy as np

OUTCOMES = (
    "success",
    "breach",
    "intrusion",
    "contact",
    "collision",
    "timeout",
    "numerical_fault",
)
"""Outcome names; an outcome code is the index into this tuple."""

RUNNING = -1
SUCCESS, BREACH, INTRUSION, CONTACT, COLLISION, TIMEOUT, NUMERICAL_FAULT = range(7)

CAPTURE, ESCORT = 0, 1

STRATEGIES = ("paper", "vertex", "otp", "dash", "feint", "goal")
"""Attacker strategy names; a strategy code is the index into this tuple."""

PAPER, VERTEX, OTP, DASH, FEINT, GOAL = range(6)

OBSTACLE_KINDS = ("static", "sine", "bounce", "waypoint")
"""Obstacle motion kinds; ``Obstacles.kind`` is the index into this tuple."""

STATIC, SINE, BOUNCE, WAYPOINT = range(4)

CONTROLLERS = ("corrected", "printed")
PPC_LAWS = ("standard", "inverse")
ABLATIONS = ("e_h_sign", "gv_axis", "ellD_sign", "fence_ff", "ppc_law", "protected_sign", "signed_distances")
"""Corrections of the corrected controller that ``Config.ablate`` can remove, one at a time
(:mod:`jaxherd.escort`)."""


PARAM_DEFAULTS = dict(
    V_A=1.2, V_D=3.0, alpha_hat=0.65, K_p=2.0, eps_P=0.5,
    kappa=1.0, K_inf=0.8, K_delta=0.5,
    K_a=4.0, K_r=1.0, Gamma_cap=8.0, K_int=2.0, Gamma_int=1.0, capture_tol=0.15,
    K_h=3.0, K_v=3.0,
    K_Ta=0.1, K_Pr=200.0, K_r_ect=10.0, Gamma_ect=8.0,
    agent_radius=0.1,
    R_e=0.8, att_speed=1.0, hold_min=0.5, hold_max=2.0, vertex_prob=0.5,
    att_avoid_range=1.0,
    x_P=(5.0, 20.0), r_P=3.0, x_T=(20.0, 20.0), r_T=2.5,
    beacon_speed=1.0, beacon_speed_abs=0.0,
    obstacle_jitter=0.5, random_phase=1.0,
    **{f"w_{name}": float(name == "paper") for name in STRATEGIES},  # the paper's attacker
    arena_lo=(-5.0, -5.0), arena_hi=(30.0, 30.0),
    P_dist=(0.0, 5.0), P_bearing=(0.0, 6.283185307179586),
    T_dist=(12.0, 16.0), T_bearing=(-0.7853981633974483, 0.7853981633974483),
    A_dist=(12.0, 18.0), A_bearing=(1.5707963267948966, 4.71238898038469),
    D_ring=(4.0, 5.5), D_jitter=0.3, D_box_prob=0.25, D_box=6.0,
    n_static=(2.0, 4.0), n_sine=(0.0, 2.0), n_bounce=(0.0, 1.0), n_waypoint=(0.0, 1.0),
    r_static=(0.6, 1.4), r_moving=(0.4, 0.8), sine_amp=(1.0, 3.0),
    v_sine=(0.1, 0.4), v_bounce=(0.1, 0.4), v_waypoint=(0.1, 0.4),
    obs_gap=0.5,
)

VECTOR_PARAMS = ("x_P", "x_T", "arena_lo", "arena_hi")
"""Fields that are a pair [x, y]."""

RANGE_PARAMS = (
    "R_e", "att_speed", "r_P", "r_T",
    "P_dist", "P_bearing", "T_dist", "T_bearing", "A_dist", "A_bearing", "D_ring",
    "n_static", "n_sine", "n_bounce", "n_waypoint",
    "r_static", "r_moving", "sine_amp", "v_sine", "v_bounce", "v_waypoint",
)
"""Fields drawn per episode: a number (fixed) or a pair [lo, hi] (uniform in
between); a leaf is ``[]`` or ``[2]``. Each episode's draw lives in its State."""

COUNT_PARAMS = ("n_static", "n_sine", "n_bounce", "n_waypoint")
"""Range fields whose values must be whole numbers."""

WEIGHT_PARAMS = tuple(f"w_{name}" for name in STRATEGIES)
"""Strategy weight names, in the order of STRATEGIES: ``Params.weights`` by name."""

PARAM_NAMES = tuple(PARAM_DEFAULTS)
"""The parameters by name, as specs, ``--set``, ``make_params`` and the tables
give them: every :class:`Params` field but ``weights``, which is given as
its :data:`WEIGHT_PARAMS` entries."""


def strategy_weights(name: str) -> dict:
    """Weight overrides that select one strategy: ``{"w_paper": 0.0, ..., f"w_{name}": 1.0}``.

    Raises:
      ValueError: on an unknown strategy name.
    """
    if name not in STRATEGIES:
        raise ValueError(f"strategy: must be one of {', '.join(STRATEGIES)}, got {name!r}")
    return {w: float(w == f"w_{name}") for w in WEIGHT_PARAMS}

DEFAULT_CHUNK_SIZE = 512
"""Episodes per compiled batch of a sweep, unless told (:func:`jaxherd.sweep.run_sweep`)."""


def beacon_speed_bound(alpha_hat, V_A, V_D, xp=np):
    """Theorem 3: V_B = min((alpha_hat V_D - V_A) / (1 + alpha_hat), V_A), with the array module
    ``xp`` (NumPy here; :func:`jaxherd.design.beacon_speed_bound` passes ``jax.numpy``)."""
    return xp.minimum((alpha_hat * V_D - V_A) / (1.0 + alpha_hat), V_A)
