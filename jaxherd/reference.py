"""Plain-NumPy, float64, one-episode re-implementation of :func:`jaxherd.sim.step`.

This module is the test suite's oracle and the benchmarks' baseline. It mirrors
the JAX step formula by formula (the same guards, floors and clips, the same
order of operations, the same outcome priority and freeze-when-dead rule, the
same counter-based ``hash_uniform`` draws), but it is written for ONE episode,
with Python control flow where the JAX code selects with ``where``.

It imports numpy only (no jax, nothing of jaxherd), so it can serve as an
independent baseline: the constants it shares with the JAX code are repeated
here and the tests check that they agree, and what the package enumerates
(the assignment's permutations, the crossing test of two paths) is written
apart here (docs/testing.md). It builds a paper episode's initial state itself
(:func:`paper_initial_state`), from the layout and the uniform draws the
reset makes with ``jax.random``, given as inputs.

As in the package, the world and the dual-stage controller are apart: the world's
step (:func:`step`) builds the controller's observation, calls
:func:`dual_stage_act` and judges the period from the physics and the report
(the fence as the containment set, the guards, the phase, J).

A state is a ``dict`` with the fields of :class:`jaxherd.types.State`, floats
as float64 arrays, counters as int32 (``att_count`` uint32), flags as bool;
``state["obstacles"]`` is a nested dict with the fields of
:class:`jaxherd.types.Obstacles` and ``state["ctrl"]`` one with the dual-stage
controller's state (:data:`CTRL_FIELDS`).
"""

from __future__ import annotations

import numpy as np

# --- Constants repeated from the JAX modules (the tests check they agree). ---
RUNNING = -1  # types
SUCCESS, BREACH, INTRUSION, CONTACT, COLLISION, TIMEOUT, NUMERICAL_FAULT = range(7)
CAPTURE, ESCORT = 0, 1
EVENT_ORDER = (COLLISION, CONTACT, INTRUSION, BREACH, SUCCESS)  # sim.EVENT_PRIORITY
TINY = 1e-12  # numerics
FAR = 1e6  # geometry: distance reported for an empty obstacle slot
R_MAX = 0.999  # escort: funnel-ratio clip (fix 6)
FLOOR = 1e-3  # escort: floor of l_a, l_d and cos(e_phi) - alpha_hat (fix 6)
CROSSING_PENALTY = 1.0  # capture: [s] per pair of crossing paths
AVOID_WEIGHT = 0.3  # attackers: weight of obstacle avoidance
EXACT_MAX_N = 6  # Config.exact_assignment: exact enumeration for N <= 6 under "auto"
PAPER, VERTEX, OTP, DASH, FEINT, GOAL, WANDER = range(7)  # types.STRATEGIES
STATIC, SINE, BOUNCE, WAYPOINT = range(4)  # types.OBSTACLE_KINDS
# scenarios: the paper layout (centre x, centre y, radius, amp x, amp y, omega, phase)
PAPER_OBSTACLES = np.array([
    [7.0, 11.5, 1.0, 0.0, 0.0, 0.0, 0.0],
    [12.0, 12.0, 1.2, 0.0, 0.0, 0.0, 0.0],
    [14.5, 18.5, 1.0, 0.0, 0.0, 0.0, 0.0],
    [17.5, 13.0, 1.3, 0.0, 0.0, 0.0, 0.0],
    [10.5, 15.0, 0.6, 2.0, -2.0, 0.12, 0.0],
    [15.5, 15.5, 0.5, -2.0, 0.0, 0.15, 1.0],
])
PAPER_ATTACKER_START = (0.0, 0.0)
PAPER_DEFENDER_RING = 4.0  # [m] from the protected-area centre
PAPER_DEFENDER_BEARINGS = (-90.0, 30.0, 150.0)  # [deg], N = 3; other N spread evenly from -90

PARAM_FIELDS = (
    "V_A", "V_D", "alpha_hat", "K_p", "eps_P", "kappa", "K_inf", "K_delta",
    "K_a", "K_r", "Gamma_cap", "K_int", "Gamma_int", "capture_tol", "K_h", "K_v",
    "K_Ta", "K_Pr", "K_r_ect", "Gamma_ect", "agent_radius",
    "R_e", "att_speed", "hold_min", "hold_max", "vertex_prob", "att_avoid_range", "wander_lean",
    "x_P", "r_P", "x_T", "r_T", "beacon_speed", "beacon_speed_abs",
    "obstacle_jitter", "random_phase",
    "weights",
    "arena_lo", "arena_hi", "P_dist", "P_bearing", "T_dist", "T_bearing", "A_dist", "A_bearing",
    "D_ring", "D_jitter", "D_box_prob", "D_box",
    "n_static", "n_sine", "n_bounce", "n_waypoint", "r_static", "r_moving", "sine_amp",
    "v_sine", "v_bounce", "v_waypoint", "obs_gap",
    "sense_sigma", "delay", "accel_max", "lag_tau", "ab_alpha", "ab_beta",
)
"""Field names of :class:`jaxherd.types.Params`, in order."""

OBSTACLE_FIELDS = ("c0", "amp", "omega", "phase", "radius", "mask",
                   "kind", "vel", "box_lo", "box_hi", "waypoints", "arc", "speed")
"""Field names of :class:`jaxherd.types.Obstacles`, in order."""

CTRL_FIELDS = ("stage", "r_pc", "slot", "c_F", "esc_steps", "xA_prev", "ellD_prev", "g_prev", "f_prev",
               "x_hat", "v_hat")
"""Field names of the dual-stage controller's state
(:class:`jaxherd.controllers.dual_stage.DualStageState`), in order."""

_INT32_FIELDS = frozenset(
    {"step", "stage", "pc_events", "slot", "esc_steps", "att_vertex", "outcome", "breaches",
     "strategy", "kind"})
_UINT32_FIELDS = frozenset({"att_count"})
_BOOL_FIELDS = frozenset({"alive", "mask"})

SUMMARY_FIELDS = ("outcome", "steps", "capture_time", "escort_time", "min_J", "min_J_hat",
                  "breaches", "pc_events", "event_time", "min_clearance", "min_gap", "peak_speed",
                  "strategy", "escape_range", "speed_fraction", "contact_speed_A", "contact_speed_D")
"""Keys of :func:`summarize`'s dict (the fields of :class:`jaxherd.types.Summary`)."""


class _P:
    """Params as float64 NumPy arrays, read by attribute like :class:`Params`."""

    def __init__(self, params):
        for name in PARAM_FIELDS:
            setattr(self, name, np.asarray(getattr(params, name), np.float64))


def _as_params(params) -> _P:
    return params if isinstance(params, _P) else _P(params)


def _convert_leaf(name, value):
    if name in _BOOL_FIELDS:
        return np.asarray(value, bool)
    if name in _UINT32_FIELDS:
        return np.asarray(value, np.uint32)
    if name in _INT32_FIELDS:
        return np.asarray(value, np.int32)
    return np.asarray(value, np.float64)


def _optional(name, value):
    return None if value is None else _convert_leaf(name, value)


def state_from_jax(state) -> dict:
    """Convert a :class:`jaxherd.types.State` (jax or numpy leaves) to a NumPy dict.

    Args:
      state: one episode's ``State`` NamedTuple (no batch axis).

    Returns:
      dict with one entry per ``State`` field: float leaves as float64 arrays,
      counters as int32 (``att_count`` uint32), ``alive`` as bool,
      ``"obstacles"`` a nested dict of the ``Obstacles`` fields (``mask`` bool) and
      ``"ctrl"`` one of the dual-stage controller's state (:data:`CTRL_FIELDS`; the
      estimator's ``x_hat`` and ``v_hat`` None without it), and ``"mism"`` None or a
      dict of the model mismatch's ``buffer`` (a pair: attacker ``[L, 2]``, defenders
      ``[L, N, 2]``, newest first; or None) and ``v_D`` (the velocity flown; or None), and
      ``"latent"``, ``"latent_at"`` None or ``State.latent``, ``State.latent_at`` (the oracle steps
      without them: its state holds None).
    """
    out = {}
    for name, value in state._asdict().items():
        if name == "obstacles":
            out[name] = {k: _convert_leaf(k, getattr(value, k)) for k in OBSTACLE_FIELDS}
        elif name == "ctrl":
            out[name] = {k: _optional(k, getattr(value, k)) for k in CTRL_FIELDS}
        elif name == "mism":
            out[name] = None if value is None else dict(
                buffer=None if value.buffer is None else (_convert_leaf("x_A", value.buffer.x_A),
                                                          _convert_leaf("x_D", value.buffer.x_D)),
                v_D=_optional("v_D", value.v_D))
        elif name in ("latent", "latent_at"):  # subset simulation's (Config.latent_draws; the oracle: None)
            out[name] = _optional(name, value)
        else:
            out[name] = _convert_leaf(name, value)
    return out


def _key(key_words):
    words = np.asarray(key_words).reshape(-1)
    return np.uint32(words[0]), np.uint32(words[1])


# --- numerics ---------------------------------------------------------------

def safe_norm(x, axis=-1, keepdims=False, min_norm=0.0):
    """Norm along ``axis``, 0 where the squared norm is <= TINY, floored at ``min_norm``."""
    sq = np.sum(x * x, axis=axis, keepdims=keepdims)
    positive = sq > TINY
    norm = np.where(positive, np.sqrt(np.where(positive, sq, 1.0)), 0.0)
    return np.maximum(norm, min_norm)


def unit_vector(x, axis=-1):
    """``x / |x|``, and the zero vector where the squared norm is <= TINY."""
    sq = np.sum(x * x, axis=axis, keepdims=True)
    positive = sq > TINY
    return np.where(positive, x / np.sqrt(np.where(positive, sq, 1.0)), 0.0)


def safe_div(num, den, fallback=0.0):
    """``num / den`` where ``|den| > TINY``, ``fallback`` elsewhere."""
    nonzero = np.abs(den) > TINY
    return np.where(nonzero, num / np.where(nonzero, den, 1.0), fallback)


def safe_sqrt(x):
    """``sqrt(x)`` where ``x > TINY``, else 0."""
    positive = x > TINY
    return np.where(positive, np.sqrt(np.where(positive, x, 1.0)), 0.0)


def saturate(v, bound):
    """Clip the length of the vector ``v [2]`` (or the rows of ``[N, 2]``) at ``bound``."""
    norm = safe_norm(v, keepdims=True)
    return v * safe_div(np.minimum(norm, bound), norm, fallback=0.0)


def rot90(v):
    """Rotate 2-vectors counter-clockwise by 90 degrees."""
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def _lowbias32(x):
    x = x ^ (x >> np.uint32(16))
    x = x * np.uint32(0x7FEB352D)
    x = x ^ (x >> np.uint32(15))
    x = x * np.uint32(0x846CA68B)
    return x ^ (x >> np.uint32(16))


def hash_uniform(k0, k1, counter):
    """The counter-based uniform draws of :func:`jaxherd.numerics.hash_uniform`.

    Args:
      k0, k1: the episode key's two uint32 words.
      counter: draw indices (any integer array; taken modulo 2**32).

    Returns:
      float32 array of the shape of ``counter``, values in [0, 1).
    """
    counter = np.asarray(counter)
    # 1-d uint32 arrays wrap silently (numpy scalars would warn on overflow).
    x = counter.reshape(-1).astype(np.uint32)
    k0, k1 = np.uint32(k0), np.uint32(k1)
    x = x * np.uint32(0x9E3779B9) + k1
    x = _lowbias32(x ^ k0)
    x = _lowbias32(x + k1)
    u = (x >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))
    return u.reshape(counter.shape)


# --- geometry and design ----------------------------------------------------

def _ring(n, offset):
    ang = (np.arange(n) + offset) * (2 * np.pi / n)
    return np.stack([np.cos(ang), np.sin(ang)], axis=-1)


def beacons(centre, eps_B, n):
    """Fence vertices ``[n, 2]``: centre + eps_B [cos(i lam), sin(i lam)]."""
    return centre + eps_B * _ring(n, 0.0)


def formation_targets(centre, eps_D, n):
    """Formation targets ``[n, 2]``: centre + eps_D [cos((i+1/2) lam), sin(...)]."""
    return centre + eps_D * _ring(n, 0.5)


def edge_frames(n):
    """Edge directions ``t [n, 2]`` and outward normals ``n_out [n, 2]``."""
    n_out = _ring(n, 0.5)
    return rot90(n_out), n_out


def edge_variables(x_A, x_D, B_i, t, n_out):
    """l_a, l_d, e_h and rho of every defender on its edge (signed), as a dict."""
    l_d = np.sum((x_D - B_i) * n_out, axis=-1)
    l_a = -np.sum((x_A - B_i) * n_out, axis=-1)
    rho = safe_norm(x_A - x_D)
    e_h = np.sum((x_D - x_A) * t, axis=-1)
    return dict(l_a=l_a, l_d=l_d, e_h=e_h, rho=rho)


def judgment_positions(l_a, l_d, rho, alpha):
    """J = l_a + alpha^2 l_d - alpha rho."""
    return l_a + alpha**2 * l_d - alpha * rho


def polygon_inner_distance(p, vertices, n_out):
    """Min over edges of the inward distance of ``p`` to the edge line."""
    return np.min(-np.sum((p - vertices) * n_out, axis=-1))


def f_eta(eta, eps_D, eps_P, alpha_hat):
    """Appendix B's f(eta)."""
    k = 1.0 - alpha_hat**2
    rho = safe_sqrt(eps_P**2 + eps_D**2 - 2.0 * eps_P * eps_D * np.cos(eta))
    return (eps_D - eps_P * np.cos(eta) - alpha_hat * rho) / k


def design(p: _P, n: int) -> dict:
    """Theorem 2/3 design: ``eps_D``, ``l_xi_min``, ``eps_B`` and ``V_B`` (dict)."""
    alpha_hat, K_p, eps_P = p.alpha_hat, p.K_p, p.eps_P
    half = np.pi / n
    # eps_D (both cases of Theorem 2).
    Psi = np.arcsin(np.clip(alpha_hat, -1.0 + 1e-7, 1.0 - 1e-7))
    root = safe_sqrt(1.0 - alpha_hat**2)
    inv_root = safe_div(1.0, root, fallback=0.0)
    if Psi > half:
        eps_D = K_p * eps_P * (np.sin(half) * alpha_hat * inv_root + np.cos(half))
    else:
        eps_D = K_p * eps_P * inv_root
    chi = (eps_P**2 + (1.0 - alpha_hat**2) * eps_D**2) / (2.0 * eps_P * eps_D)
    eta_star = np.arccos(np.clip(chi, -1.0 + 1e-7, 1.0 - 1e-7))
    f_ends = np.minimum(f_eta(0.0, eps_D, eps_P, alpha_hat), f_eta(half, eps_D, eps_P, alpha_hat))
    if (chi <= 1.0) and (eta_star <= half):
        l_xi_min = np.minimum(f_ends, f_eta(eta_star, eps_D, eps_P, alpha_hat))
    else:
        l_xi_min = f_ends
    eps_B = (eps_D - l_xi_min) / np.cos(half)
    V_B = np.minimum((alpha_hat * p.V_D - p.V_A) / (1.0 + alpha_hat), p.V_A)
    return dict(eps_D=eps_D, l_xi_min=l_xi_min, eps_B=eps_B, V_B=V_B)


def beacon_speed_mps(p: _P, V_B_theory):
    """The beacon's speed [m/s]: ``beacon_speed_abs`` if positive, else ``beacon_speed`` times max(V_B, 0)."""
    if p.beacon_speed_abs > 0:
        return p.beacon_speed_abs
    return p.beacon_speed * np.maximum(V_B_theory, 0.0)


# --- world ------------------------------------------------------------------

def periodic(x, period):
    """``x - period * floor(x / period)``: ``x`` modulo a positive period."""
    return x - period * np.floor(x / period)


def fold(x, lo, hi):
    """Reflect ``x`` into ``[lo, hi]`` (triangle wave); ``lo`` where the interval is empty."""
    width = hi - lo
    ok = width > TINY
    w = np.where(ok, width, 1.0)
    y = np.clip(periodic(x - lo, 2.0 * w), 0.0, 2.0 * w)
    return np.where(ok, lo + w - np.abs(y - w), lo)


def waypoint_position(waypoints, arc, speed, t):
    """Position on the closed polygon through ``waypoints [K, 2]`` after ``speed t`` of travel.

    ``arc [K + 1]``: arc length to each waypoint, the loop's length last; the
    last leg takes every arc length beyond its start.
    """
    total = arc[-1]
    safe_total = total if total > TINY else 1.0
    s = np.clip(periodic(speed * t, safe_total), 0.0, safe_total)
    k = len(waypoints)
    leg = next(j for j in range(k) if s >= arc[j] and (j == k - 1 or s < arc[j + 1]))
    frac = safe_div(s - arc[leg], arc[leg + 1] - arc[leg])
    return waypoints[leg] + frac * (waypoints[(leg + 1) % k] - waypoints[leg])


def obstacle_centres(obs: dict, t):
    """Obstacle centres ``[M, 2]`` at time ``t``, each by its kind."""
    out = np.array(obs["c0"], np.float64)
    for j, kind in enumerate(obs["kind"]):
        if kind == SINE:
            out[j] = obs["c0"][j] + obs["amp"][j] * np.sin(obs["omega"][j] * t + obs["phase"][j])
        elif kind == BOUNCE:
            out[j] = fold(obs["c0"][j] + obs["vel"][j] * t, obs["box_lo"][j], obs["box_hi"][j])
        elif kind == WAYPOINT:
            out[j] = waypoint_position(obs["waypoints"][j], obs["arc"][j], obs["speed"][j], t)
    return out


def obstacle_distance(points, centres, obs: dict):
    """Distance of ``points [..., 2]`` to every obstacle boundary ``[..., M]`` and
    the unit vectors from the centres ``[..., M, 2]``."""
    diff = points[..., None, :] - centres
    norm = safe_norm(diff)
    return np.where(obs["mask"], norm - obs["radius"], FAR), diff * safe_div(1.0, norm)[..., None]


def repulsion(points, centres, obs: dict, gain, reach, d_floor=1e-2):
    """Obstacle repulsion on ``points [..., 2]`` and their clearances ``[...]``."""
    dist, unit = obstacle_distance(points, centres, obs)
    inv_d = 1.0 / np.maximum(dist, d_floor)
    active = dist < reach
    mag = np.where(active, gain * (inv_d - 1.0 / reach) * inv_d * inv_d, 0.0)
    return np.sum(mag[..., None] * unit, axis=-2), np.min(dist, axis=-1, initial=FAR)


# --- capture stage ----------------------------------------------------------

def segments_cross(a, b, c, d):
    """Whether segments ab and cd cross at a point inside both (touching or collinear ones do not).

    Written apart from :func:`jaxherd.assignment.segments_cross` (which compares
    the sides each segment's ends lie on): the crossing point
    ``a + t (b - a) = c + s (d - c)`` by Cramer's rule, with both ``t`` and
    ``s`` strictly between 0 and 1, compared without dividing.
    """
    r, q, w = b - a, d - c, c - a
    den = r[..., 0] * q[..., 1] - r[..., 1] * q[..., 0]  # 0: parallel or collinear
    t_num = w[..., 0] * q[..., 1] - w[..., 1] * q[..., 0]  # t = t_num / den
    s_num = w[..., 0] * r[..., 1] - w[..., 1] * r[..., 0]  # s = s_num / den
    sign, size = np.sign(den), np.abs(den)
    return ((size > 0) & (t_num * sign > 0) & (t_num * sign < size)
            & (s_num * sign > 0) & (s_num * sign < size))


def assign_exact(x_D, targets, V_D, crossing_penalty=CROSSING_PENALTY) -> np.ndarray:
    """Exact min over all N! assignments of travel time + penalty per crossing pair.

    A depth-first search: defender 0 takes each free target in increasing
    order, then defender 1, and so on, so the complete assignments come in
    lexicographic order and a tie goes to the first of them (the order in which
    :func:`jaxherd.assignment.assign_exact` enumerates its permutations).

    Args:
      x_D: defenders ``[N, 2]``.
      targets: formation targets ``[N, 2]``.
      V_D: defender speed bound.
      crossing_penalty: travel time charged per pair of crossing paths [s].

    Returns:
      ``slot [N]`` int32: defender i goes to target ``slot[i]``.
    """
    n = x_D.shape[0]
    cost = safe_norm(x_D[:, None, :] - targets[None, :, :]) / V_D
    # crosses[k, l, i, j]: path x_D[k] -> targets[l] crosses path x_D[i] -> targets[j].
    crosses = segments_cross(x_D[:, None, None, None, :], targets[None, :, None, None, :],
                             x_D[None, None, :, None, :], targets[None, None, None, :, :])
    slot: list[int] = []
    best = [np.inf, None]

    def extend(travel: float, crossings: int) -> None:
        i = len(slot)
        if i == n:
            total = travel + crossing_penalty * crossings
            if total < best[0]:  # strictly: the first of equal totals stays
                best[:] = [total, list(slot)]
            return
        for j in range(n):
            if j not in slot:
                new = sum(bool(crosses[k, slot[k], i, j]) for k in range(i))
                slot.append(j)
                extend(travel + cost[i, j], crossings + new)
                slot.pop()

    extend(0.0, 0)
    return np.asarray(best[1], np.int32)


def assign_hungarian(x_D, targets, V_D) -> np.ndarray:
    """Minimum total travel time (SciPy's ``linear_sum_assignment``).

    Raises:
      NotImplementedError: if SciPy is not installed.
    """
    try:
        from scipy.optimize import linear_sum_assignment
    except ImportError:  # pragma: no cover - depends on the environment
        raise NotImplementedError("the Hungarian assignment of the reference needs SciPy") from None
    cost = safe_norm(x_D[:, None, :] - targets[None, :, :]) / V_D
    i, j = linear_sum_assignment(cost)
    slot = np.zeros(x_D.shape[0], np.int32)
    slot[i] = j
    return slot


def _exact_assignment(config) -> bool:
    if config.assignment == "auto":
        return config.N <= EXACT_MAX_N
    return config.assignment == "exact"


def assign(config, x_D, targets, V_D) -> np.ndarray:
    """Formation slot of every defender ``[N]`` (exact or Hungarian, per config)."""
    if _exact_assignment(config):
        return assign_exact(x_D, targets, V_D)
    return assign_hungarian(x_D, targets, V_D)


def tracking_control(x_D, targets_of_defender, centres, obs, p: _P):
    """Capture-stage APF tracking ``u [N, 2]``, saturated at V_D."""
    n = x_D.shape[0]
    f_att = p.K_a * (targets_of_defender - x_D)
    f_obs, _ = repulsion(x_D, centres, obs, p.K_r, p.Gamma_cap)
    f_int = np.zeros_like(x_D)
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            diff = x_D[i] - x_D[j]
            rho = safe_norm(diff)
            if rho < p.Gamma_int:
                f_int[i] += p.K_int * (safe_div(1.0, rho, fallback=0.0) - 1.0 / p.Gamma_int) * diff
    return saturate(f_att + f_obs + f_int, p.V_D)


def capture_complete(x_A, x_D, slot, r_pc, dsn, p: _P, n: int) -> bool:
    """Defenders within ``capture_tol`` of their targets, attacker inside, every J > 0."""
    targets = formation_targets(r_pc, dsn["eps_D"], n)
    near = np.all(safe_norm(x_D - targets[slot]) < p.capture_tol)
    B = beacons(r_pc, dsn["eps_B"], n)
    t, n_out = edge_frames(n)
    inside = polygon_inner_distance(x_A, B, n_out) > 0
    ev = edge_variables(x_A, x_D, B[slot], t[slot], n_out[slot])
    J = judgment_positions(ev["l_a"], ev["l_d"], ev["rho"], p.V_A / p.V_D)
    wins = np.all((J > 0) & (ev["l_a"] > 0) & (ev["l_d"] > 0))
    return bool(near and inside and wins)


# --- escort stage -----------------------------------------------------------

def _ppc_rate(e, s, s_dot, gain, law):
    r = np.clip(safe_div(e, s), -R_MAX, R_MAX)
    eps = np.arctanh(r)
    weight = 1.0 if law == "standard" else 1.0 - r**2
    return r * s_dot - gain * eps * s * weight


def _corrected(config) -> bool:
    """The corrected dual-stage controller: every name but ``"printed"`` (``dual_stage``,
    its alias ``corrected``, and the controllers built on it)."""
    return config.controller != "printed"


def _law(config) -> str:
    if config.ppc_law is not None:
        return config.ppc_law
    return "standard" if _corrected(config) else "inverse"


def game_layer(config, x_A, xA_prev, x_D, B_edge, t_edge, n_edge, v_Fc, tau,
               ellD_prev, g_prev, f_prev, have_prev, p: _P, xA_dot=None):
    """Escort control ``u [N, 2]`` and the current ``l_D``, ``g~``, ``f~`` ``[N]``; ``xA_dot``
    an estimate of the attacker's velocity (None: the finite difference)."""
    dt = config.dt
    corrected = _corrected(config)
    ev = edge_variables(x_A, x_D, B_edge, t_edge, n_edge)
    if corrected:
        l_a, l_d, e_h = ev["l_a"], ev["l_d"], ev["e_h"]
    else:
        l_a, l_d, e_h = np.abs(ev["l_a"]), np.abs(ev["l_d"]), -ev["e_h"]
    l_a = np.maximum(l_a, FLOOR)
    l_d = np.maximum(l_d, FLOOR)
    cos_e = np.clip(safe_div(l_a + l_d, ev["rho"], fallback=1.0), 0.0, 1.0)
    # Tolerances of eq. (Rewrite).
    a_hat = p.alpha_hat
    F = (l_a / a_hat) * np.maximum(cos_e - a_hat, FLOOR) / (1.0 - a_hat * cos_e)
    tan_bar_psi = safe_sqrt(1.0 - a_hat**2) / a_hat
    ell_D, f_t, g_t = (1.0 - p.K_delta) * F, p.K_delta * F, (l_d + l_a) * tan_bar_psi
    # Funnel rho(tau) and its rate.
    decay = (1.0 - p.K_inf) * np.exp(-p.kappa * tau)
    rho, rho_dot = decay + p.K_inf, -p.kappa * decay

    if have_prev:
        xA_dot = (x_A - xA_prev) / dt if xA_dot is None else xA_dot
        ell_dot, g_dot, f_dot = (ell_D - ellD_prev) / dt, (g_t - g_prev) / dt, (f_t - f_prev) / dt
    else:
        xA_dot = np.zeros(2)
        ell_dot = g_dot = f_dot = np.zeros_like(ell_D)
    s_h, s_v = g_t * rho, f_t * rho
    sdot_h = g_dot * rho + g_t * rho_dot
    sdot_v = f_dot * rho + f_t * rho_dot
    e_v = l_d - ell_D
    law = _law(config)
    eh_dot = _ppc_rate(e_h, s_h, sdot_h, p.K_h, law)
    ev_dot = _ppc_rate(e_v, s_v, sdot_v, p.K_v, law)
    g_h = eh_dot + np.sum(xA_dot * t_edge, axis=-1)
    if corrected:
        g_n = ev_dot + ell_dot + np.sum(v_Fc * n_edge, axis=-1)
        u = g_h[:, None] * t_edge + g_n[:, None] * n_edge
    else:
        g_v = ev_dot - ell_dot
        u = g_h[:, None] * t_edge + g_v[:, None] * rot90(t_edge)
    return saturate(u, p.V_D), ell_D, g_t, f_t


def plan_layer(config, x_D, centres, obs, V_B, x_P, x_T, p: _P):
    """Fence velocity ``[2]``: the saturated sum of the defenders' plan-layer forces."""
    f_goal = p.K_Ta * (x_T - x_D)
    diff = x_D - x_P
    d2 = np.maximum(np.sum(diff * diff, axis=-1), 1e-6)
    sign = 1.0 if _corrected(config) else -1.0
    f_prot = sign * p.K_Pr * diff / (d2**2)[:, None]
    f_obs, _ = repulsion(x_D, centres, obs, p.K_r_ect, p.Gamma_ect)
    return saturate(np.sum(f_goal + f_prot + f_obs, axis=0), V_B)


# --- attacker ---------------------------------------------------------------

def draw_segment(k0, k1, count, p: _P, n: int):
    """Heading segment number ``count``: ``(hold, vertex, angle)``.

    ``angle`` is computed in float32 as in the JAX code (float32 draw times
    float32(2 pi)), then widened to float64.
    """
    counter = np.full(3, count, np.uint32) * np.uint32(3) + np.arange(3, dtype=np.uint32)
    u = hash_uniform(k0, k1, counter)
    hold = p.hold_min + np.float64(u[0]) * (p.hold_max - p.hold_min)
    if u[1] < p.vertex_prob:
        vertex = min(int((u[2] * np.float32(n)).astype(np.int32)), n - 1)
    else:
        vertex = -1
    angle = np.float64(np.float32(2 * np.pi) * u[2])
    return hold, vertex, angle


def vertex_target(x_A, x_D, slot, B):
    """The fence vertex between the two adjacent defenders nearest to the attacker ``[2]``."""
    guard = np.argsort(slot)
    d = safe_norm(x_A - x_D[guard])
    return B[int(np.argmin(d + np.roll(d, 1)))]


def risk_margins(x_A, x_D, slot, B, alpha):
    """RM = J / (1 - alpha^2) of every defender on its own edge ``[N]``."""
    t_all, n_all = edge_frames(B.shape[0])
    ev = edge_variables(x_A, x_D, B[slot], t_all[slot], n_all[slot])
    return safe_div(judgment_positions(ev["l_a"], ev["l_d"], ev["rho"], alpha), 1.0 - alpha**2)


def otp_target(x_A, x_D, slot, B, alpha):
    """Foot of the Apollonius centre on the edge of smallest risk margin, clipped to the edge."""
    n = B.shape[0]
    d = int(np.argmin(risk_margins(x_A, x_D, slot, B, alpha)))
    t_all, _ = edge_frames(n)
    edge = int(slot[d])
    start, direction = B[edge], t_all[edge]
    length = safe_norm(B[1] - B[0])  # every edge of the regular fence
    centre = (x_A - alpha**2 * x_D[d]) / (1.0 - alpha**2)
    s = np.clip(np.sum((centre - start) * direction), 0.0, length)
    return start + s * direction


def attacker_velocity(x_A, x_D, slot, escorting, B, vertex, angle, count, state: dict, centres, obs,
                      p: _P):
    """Attacker velocity ``[2]``: evasion, else the strategy's drive; plus mild obstacle avoidance.

    ``state`` supplies the episode's traits (strategy, escape range, speed
    fraction, headings) and the protected-area centre.
    """
    strategy = int(state["strategy"])
    x_P = state["x_P"]
    diff = x_A - x_D
    rho = safe_norm(diff)
    near = rho < state["escape_range"]
    r = np.maximum(rho, 1e-3)
    mag = np.where(near, (1.0 / r - 1.0 / state["escape_range"]) / r**2, 0.0)
    f_ev = np.sum(mag[:, None] * unit_vector(diff), axis=0)
    paper = unit_vector(B[vertex] - x_A) if vertex >= 0 else np.array([np.cos(angle), np.sin(angle)])
    if np.any(near):
        # WANDER keeps leaning toward its breakthrough heading while it evades.
        lean = p.wander_lean if escorting and strategy == WANDER else 0.0
        heading = unit_vector(f_ev) + lean * paper
    elif not escorting or strategy == GOAL:
        heading = unit_vector(x_P - x_A)
    elif strategy in (PAPER, WANDER):
        heading = paper
    elif strategy == VERTEX:
        heading = unit_vector(vertex_target(x_A, x_D, slot, B) - x_A)
    elif strategy == OTP:
        alpha = state["speed_fraction"] * p.V_A / p.V_D
        heading = unit_vector(otp_target(x_A, x_D, slot, B, alpha) - x_A)
    else:
        # DASH holds heading 0; FEINT alternates, segment number count - 1.
        h = state["headings"][0 if strategy == DASH else (int(count) + 1) % 2]
        heading = np.array([np.cos(h), np.sin(h)])
    f_obs, _ = repulsion(x_A, centres, obs, 1.0, p.att_avoid_range)
    return state["speed_fraction"] * p.V_A * unit_vector(heading + AVOID_WEIGHT * f_obs)


def no_contact(u, x_A, x_D, v_D, p: _P, dt):
    """The attacker's no-contact safety filter (the reference of ``adversary.safety.no_contact``).

    The nearest velocity to ``u`` in the speed disc with no component toward any defender within
    ``agent_radius + (V_A + V_D) dt``, now or where its velocity ``v_D`` of the period takes it by
    the period's end: the Euclidean projection onto a 2-D cone, searched over its candidate points
    (``u``, ``u`` on each constraint's line, the origin).
    """
    u = np.asarray(u, np.float64)
    x_D = np.asarray(x_D, np.float64)
    reach = p.agent_radius + (p.V_A + p.V_D) * dt
    toward = []
    for x, v in zip(x_D, np.asarray(v_D, np.float64), strict=True):
        if np.linalg.norm(x - x_A) < reach:
            toward += [r / np.linalg.norm(r) for r in (x - x_A, x + dt * v - x_A) if np.linalg.norm(r) > 0]
    candidates = [u] + [u - (t @ u) * t for t in toward] + [np.zeros(2)]
    tol = 1e-5 * float(p.V_A)
    feasible = [c for c in candidates if all(t @ c <= tol for t in toward)]
    best = min(feasible, key=lambda c: float((c - u) @ (c - u)))
    norm = np.linalg.norm(best)
    return best if norm <= p.V_A else best * (p.V_A / norm)


# --- continuous-time events --------------------------------------------------
# Written apart from jaxherd.events: the textbook quadratic formula with
# Python branches where the JAX code selects branch-free.

def entry_time(p0, p1, centre0, centre1, radius):
    """First fraction s in [0, 1] with |p(s) - centre(s)| < radius (both linear in s), or None."""
    d0 = np.asarray(p0, np.float64) - centre0
    d1 = np.asarray(p1, np.float64) - centre1
    if d0 @ d0 < radius**2:
        return 0.0
    w = d1 - d0
    a, b, c = w @ w, 2.0 * (d0 @ w), d0 @ d0 - radius**2
    if d1 @ d1 < radius**2:  # inside at the end: the entry is the smaller root, in [0, 1]
        return float(min(max((-b - np.sqrt(max(b * b - 4 * a * c, 0.0))) / (2 * a), 0.0), 1.0))
    if a == 0.0 or b * b - 4 * a * c <= 0.0:
        return None
    s = (-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)
    return float(s) if 0.0 <= s <= 1.0 else None


def closest_distance(p0, p1, centre0, centre1, s_end):
    """Smallest |p(s) - centre(s)| for s in [0, s_end]."""
    d0 = np.asarray(p0, np.float64) - centre0
    w = (np.asarray(p1, np.float64) - centre1) - d0
    s = 0.0 if w @ w == 0.0 else float(np.clip(-(d0 @ w) / (w @ w), 0.0, s_end))
    return float(np.linalg.norm(d0 + s * w))


def exit_time(x_A, x_A1, B, B1, n_out):
    """First fraction at which the attacker leaves the translating convex fence, or None."""
    first = None
    for i in range(len(n_out)):
        l0 = -float((x_A - B[i]) @ n_out[i])
        l1 = -float((x_A1 - B1[i]) @ n_out[i])
        if l0 < 0:
            return 0.0
        if l1 < 0:
            s = min(max(l0 / (l0 - l1), 0.0), 1.0)
            first = s if first is None else min(first, s)
    return first


def judge_period(state, p: _P, n, start, end, centres1, escorting, eps_B, n_out) -> dict:
    """The earliest event of one period (ties in the priority collision, contact,
    intrusion, breach, success).

    Returns:
      ``{"event": code or None, "s": its fraction, "breach": the exit fraction or
      None, "lead": how far the next event of another kind follows, or None}``.
    """
    (x_A, x_D, c_F), (x_A1, x_D1, c_F1) = start, end
    obs, centres0 = state["obstacles"], state["centres"]
    found = []
    agents0 = [x_A, *x_D]
    agents1 = [x_A1, *x_D1]
    for j in range(len(obs["radius"])):
        if not obs["mask"][j]:
            continue
        for a0, a1 in zip(agents0, agents1, strict=True):
            found.append((entry_time(a0, a1, centres0[j], centres1[j], obs["radius"][j] + p.agent_radius),
                          COLLISION))
    for i in range(n):
        found.append((entry_time(x_A, x_A1, x_D[i], x_D1[i], p.agent_radius), CONTACT))
    found.append((entry_time(x_A, x_A1, state["x_P"], state["x_P"], state["r_P"]), INTRUSION))
    breach = None
    if escorting:
        breach = exit_time(x_A, x_A1, beacons(c_F, eps_B, n), beacons(c_F1, eps_B, n), n_out)
        found.append((breach, BREACH))
        found.append((entry_time(x_A, x_A1, state["x_T"], state["x_T"], state["r_T"]), SUCCESS))
    happened = sorted((s, EVENT_ORDER.index(code), code) for s, code in found if s is not None)
    if not happened:
        return dict(event=None, s=1.0, breach=breach, lead=None)
    s, _, code = happened[0]
    others = [t for t, _, c in happened if c != code]
    return dict(event=code, s=s, breach=breach, lead=others[0] - s if others else None)


def contact_speeds(start, end, u_A, u_D, radius):
    """At the first attacker-defender contact of a period (ties: the lower index), the attacker's
    and the defender's velocity components toward each other along the line between them."""
    (x_A, x_D), (x_A1, x_D1) = start, end
    times = [entry_time(x_A, x_A1, x_D[i], x_D1[i], radius) for i in range(len(x_D))]
    i = min((s, i) for i, s in enumerate(times) if s is not None)[1]
    d = x_A - x_D[i] + times[i] * ((x_A1 - x_D1[i]) - (x_A - x_D[i]))
    toward = d / np.linalg.norm(d)  # from the defender to the attacker
    return -(toward @ u_A), toward @ u_D[i]


def swept_minima(state, start, end, centres1, s_end):
    """Smallest agent-to-obstacle boundary distance and attacker-defender distance over [0, s_end]."""
    (x_A, x_D), (x_A1, x_D1) = start, end
    obs, centres0 = state["obstacles"], state["centres"]
    clearance = FAR
    for j in range(len(obs["radius"])):
        if obs["mask"][j]:
            for a0, a1 in zip([x_A, *x_D], [x_A1, *x_D1], strict=True):
                clearance = min(clearance, closest_distance(a0, a1, centres0[j], centres1[j], s_end)
                                - float(obs["radius"][j]))
    gap = min(closest_distance(x_A, x_A1, x_D[i], x_D1[i], s_end) for i in range(len(x_D)))
    return clearance, gap


# --- initial state of a paper episode ---------------------------------------

PAPER_DRAWS = {"jitter": (len(PAPER_OBSTACLES), 2), "phase": (len(PAPER_OBSTACLES),), "strategy": (),
               "escape_range": (), "speed_fraction": (), "headings": (2,), "areas": (2,)}
"""The random inputs of a paper episode's reset and their shapes: uniform draws in [0, 1)."""


def strategy_weights(p: _P) -> np.ndarray:
    """The strategy weights ``[7]`` in the order PAPER .. WANDER (not normalised)."""
    return p.weights


def from_range(u, value):
    """``lo + u (hi - lo)`` of a range parameter (a number, or a pair ``[lo, hi]``)."""
    lo, hi = np.broadcast_to(value, (2,))
    return lo + u * (hi - lo)


def paper_defenders(x_P, n: int) -> np.ndarray:
    """Defender starts ``[n, 2]`` on the 4 m ring around ``x_P``: the paper's bearings for
    n = 3, else n bearings spread evenly from -90 deg."""
    if n == 3:
        bearings = np.deg2rad(np.array(PAPER_DEFENDER_BEARINGS))
    else:
        bearings = np.deg2rad(-90.0) + 2 * np.pi * np.arange(n) / n
    return x_P + PAPER_DEFENDER_RING * np.stack([np.cos(bearings), np.sin(bearings)], axis=-1)


def paper_obstacles(m: int, jitter, phase, p: _P) -> dict:
    """The six paper obstacles in the first of ``m`` slots (the rest masked out).

    Centres move by ``obstacle_jitter (2 jitter - 1)`` per axis; a moving
    obstacle takes the phase ``2 pi phase`` when ``random_phase`` is on, else
    the table's.
    """
    k = len(PAPER_OBSTACLES)
    if m < k:
        raise ValueError(f"the paper scenario needs M >= {k} obstacle slots, got M={m}")
    table = PAPER_OBSTACLES
    moving = table[:, 5] > 0
    drawn = 2 * np.pi * np.asarray(phase, np.float64)
    pad = m - k

    def slots(x, fill=0.0):
        return np.concatenate([x, np.full((pad,) + x.shape[1:], fill)])

    omega = slots(table[:, 5])
    return dict(
        c0=slots(table[:, :2] + (2.0 * np.asarray(jitter, np.float64) - 1.0) * p.obstacle_jitter),
        amp=slots(table[:, 3:5]), omega=omega,
        phase=slots(np.where(moving & (p.random_phase > 0), drawn, table[:, 6])),
        radius=slots(table[:, 2], 1.0), mask=np.arange(m) < k,
        kind=np.where(omega > 0, SINE, STATIC).astype(np.int32),
        vel=np.zeros((m, 2)), box_lo=np.zeros((m, 2)), box_hi=np.zeros((m, 2)),
        waypoints=np.zeros((m, 0, 2)), arc=np.zeros((m, 1)), speed=np.zeros(m))


def draw_strategy(u, p: _P) -> int:
    """Strategy code at quantile ``u`` of the normalised weights (a zero weight is never drawn)."""
    cum = np.cumsum(strategy_weights(p))
    return min(int(np.sum(cum <= u * cum[-1])), len(cum) - 1)


def paper_initial_state(config, params, draws: dict) -> dict:
    """The state at t = 0 of a paper episode, from the layout and the reset's random draws.

    Everything is derived here from the documented inputs: the attacker at the
    origin, the defenders on their ring (:func:`paper_defenders`), the six
    obstacles (:func:`paper_obstacles`), the attacker's traits and the area
    radii from their ranges, the first pursuit circle on the attacker and its
    formation slots (:func:`assign`), the obstacle geometry at t = 0.

    Args:
      config: a :class:`jaxherd.types.Config` (``N``, ``M``, ``assignment``).
      params: a :class:`jaxherd.types.Params` (jax or numpy leaves).
      draws: uniform draws in [0, 1) by the names and shapes of :data:`PAPER_DRAWS`:
        ``jitter`` and ``phase`` of the obstacles, the attacker's ``strategy``,
        ``escape_range``, ``speed_fraction`` and ``headings`` (times 2 pi), and
        ``areas`` (the quantiles of ``r_P`` and ``r_T``).

    Returns:
      A state dict like :func:`state_from_jax`'s.
    """
    p = _as_params(params)
    draws = {name: np.asarray(draws[name], np.float64) for name in PAPER_DRAWS}
    for name, shape in PAPER_DRAWS.items():
        if draws[name].shape != shape:
            raise ValueError(f"draws[{name!r}]: shape {shape} expected, got {draws[name].shape}")
    n = config.N
    x_A = np.array(PAPER_ATTACKER_START, np.float64)
    x_D = paper_defenders(p.x_P, n)
    obs = paper_obstacles(config.M, draws["jitter"], draws["phase"], p)
    centres = obstacle_centres(obs, 0.0)
    obs_dist, obs_unit = obstacle_distance(np.concatenate([x_A[None], x_D]), centres, obs)
    zero, inf = np.float64(0.0), np.float64(np.inf)
    return dict(
        step=np.int32(0), x_A=x_A, x_D=x_D, ctrl=dual_stage_init(config, p, x_A, x_D),
        stage=np.int32(CAPTURE), pc_events=np.int32(0), slot=np.full(n, -1, np.int32),
        esc_steps=np.int32(0),
        att_count=np.uint32(0), att_timer=zero, att_vertex=np.int32(-1), att_angle=zero,
        strategy=np.int32(draw_strategy(draws["strategy"], p)),
        escape_range=from_range(draws["escape_range"], p.R_e),
        speed_fraction=from_range(draws["speed_fraction"], p.att_speed),
        headings=2 * np.pi * draws["headings"],
        x_P=p.x_P.copy(), r_P=from_range(draws["areas"][0], p.r_P),
        x_T=p.x_T.copy(), r_T=from_range(draws["areas"][1], p.r_T),
        obstacles=obs, centres=centres, centres_next=obstacle_centres(obs, np.float64(config.dt)),
        obs_dist=obs_dist, obs_unit=obs_unit,
        alive=np.bool_(True), outcome=np.int32(RUNNING),
        capture_time=inf, min_J=inf, min_J_hat=inf, breaches=np.int32(0),
        event_time=inf, min_clearance=inf, min_gap=inf, peak_speed=zero,
        contact_speed_A=zero, contact_speed_D=zero, mism=mismatch_init(config, x_A, x_D), latent=None,
        latent_at=None,
    )


# --- model mismatch ---------------------------------------------------------

def mismatch_init(config, x_A, x_D):
    """The world's mismatch state at reset (``jaxherd.mismatch.initial``): None, or the
    delay buffer (the start, ``delay_max + 1`` times) and the defenders' velocity (0)."""
    if not (config.noise or config.delay_max > 0 or config.inertia != "none"):
        return None
    length = config.delay_max + 1
    buffer = (np.repeat(x_A[None], length, 0), np.repeat(x_D[None], length, 0)) if config.delay_max else None
    return dict(buffer=buffer, v_D=np.zeros_like(x_D) if config.inertia != "none" else None)


def measure(config, p: _P, step: int, mism, x_A, x_D, noise):
    """What the controller sees (``jaxherd.mismatch.measure``): the positions with
    ``sense_sigma`` times the standard normal draws ``noise [N + 1, 2]`` added (the
    attacker's first), then ``delay`` periods back in the buffer.

    Returns:
      ``(measured, seen, mism)``: pairs ``(x_A, x_D)`` and the new mismatch state.
    """
    if config.noise:
        x_A, x_D = x_A + p.sense_sigma * noise[0], x_D + p.sense_sigma * noise[1:]
    measured = (x_A, x_D)
    if not config.delay_max:
        return measured, measured, mism
    if step == 0:  # the first observation fills the buffer
        buf_A, buf_D = mismatch_init(config, x_A, x_D)["buffer"]
    else:
        buf_A = np.concatenate([x_A[None], mism["buffer"][0][:-1]])
        buf_D = np.concatenate([x_D[None], mism["buffer"][1][:-1]])
    d = int(min(max(np.round(p.delay), 0), config.delay_max))
    return measured, (buf_A[d], buf_D[d]), dict(mism, buffer=(buf_A, buf_D))


def fly(config, p: _P, v_prev, u):
    """The velocity flown (``jaxherd.mismatch.fly``): the lag ``tau v' = u - v`` over one
    period, then the change clipped at ``accel_max dt`` (with the lag, only if positive)."""
    dt = config.dt
    if config.inertia == "lag":
        u = u + (v_prev - u) * np.exp(-dt / p.lag_tau)
        if not p.accel_max > 0:
            return u
    return v_prev + saturate(u - v_prev, p.accel_max * dt)


def alpha_beta(x_hat, v_hat, z, dt, a, b):
    """One α-β filter update on the measured position ``z``: ``(x_hat', v_hat')``."""
    residual = z - (x_hat + dt * v_hat)
    return x_hat + dt * v_hat + a * residual, v_hat + b / dt * residual


# --- step, rollout, summary -------------------------------------------------

def _scalar(value, dtype):
    return np.asarray(value, dtype)


def dual_stage_init(config, p: _P, x_A, x_D) -> dict:
    """The dual-stage controller's state at t = 0: the pursuit circle on the attacker, its
    formation assigned."""
    n = config.N
    targets = formation_targets(x_A, design(p, n)["eps_D"], n)
    estimator = config.estimator == "alpha_beta"
    return dict(stage=np.int32(CAPTURE), r_pc=x_A.copy(), slot=assign(config, x_D, targets, p.V_D),
                c_F=x_A.copy(), esc_steps=np.int32(0), xA_prev=x_A.copy(),
                ellD_prev=np.zeros(n), g_prev=np.zeros(n), f_prev=np.zeros(n),
                x_hat=x_A.copy() if estimator else None, v_hat=np.zeros(2) if estimator else None)


def dual_stage_act(config, p: _P, obs: dict, ctrl: dict):
    """One period of the dual-stage controller (the reference of ``dual_stage.act``).

    Args:
      obs: what it sees: ``x_A``, ``x_D``, ``centres``, ``obstacles``, ``x_P``, ``x_T``.
      ctrl: its state (:data:`CTRL_FIELDS`).

    Returns:
      ``(u_D [N, 2], next ctrl, report)``; the report holds the fence (its centre
      ``c_F`` and beacons ``B`` at the period start, ``v_Fc``, outward normals ``n_out``,
      ``eps_B``), ``slot``, ``escorting``,
      ``J``, ``J_hat`` and the pursuit-circle ``event``.
    """
    n, dt = config.N, config.dt
    dsn = design(p, n)
    V_B = beacon_speed_mps(p, dsn["V_B"])
    alpha = p.V_A / p.V_D
    x_A, x_D = obs["x_A"], obs["x_D"]
    centres, obstacles = obs["centres"], obs["obstacles"]
    capturing = int(ctrl["stage"]) == CAPTURE
    x_hat, v_hat = ctrl["x_hat"], ctrl["v_hat"]
    if config.estimator == "alpha_beta":  # the filtered attacker position replaces the measured one
        x_hat, v_hat = alpha_beta(x_hat, v_hat, x_A, dt, p.ab_alpha, p.ab_beta)
        x_A = x_hat

    # Capture stage: pursuit-circle event, then reassignment to the new targets.
    event = capturing and bool(safe_norm(x_A - ctrl["r_pc"]) >= p.eps_P)
    r_pc = x_A.copy() if event else ctrl["r_pc"]
    targets = formation_targets(r_pc, dsn["eps_D"], n)
    slot = assign(config, x_D, targets, p.V_D) if event else ctrl["slot"]
    done_capture = capturing and capture_complete(x_A, x_D, slot, r_pc, dsn, p, n)
    escorting = (not capturing) or done_capture
    c_F = r_pc.copy() if done_capture else ctrl["c_F"]

    # Escort geometry (computed in both stages, as in the JAX step: the game
    # layer's l_D, g~ and f~ are stored whatever the stage).
    B = beacons(c_F, dsn["eps_B"], n)
    t_all, n_all = edge_frames(n)
    B_e, t_e, n_e = B[slot], t_all[slot], n_all[slot]
    v_Fc = plan_layer(config, x_D, centres, obstacles, V_B, obs["x_P"], obs["x_T"], p)
    u_esc, ell_D, g_t, f_t = game_layer(
        config, x_A, ctrl["xA_prev"], x_D, B_e, t_e, n_e, v_Fc,
        np.float64(ctrl["esc_steps"]) * dt, ctrl["ellD_prev"], ctrl["g_prev"], ctrl["f_prev"],
        int(ctrl["esc_steps"]) > 0, p, v_hat)
    if escorting:
        u_D = u_esc
    else:
        u_D = tracking_control(x_D, targets[slot], centres, obstacles, p)
        v_Fc = np.zeros(2)
    ev = edge_variables(x_A, x_D, B_e, t_e, n_e)
    report = dict(c_F=c_F, B=B, v_Fc=v_Fc, n_out=n_all, eps_B=dsn["eps_B"], slot=np.array(slot, np.int32),
                  escorting=escorting, event=event,
                  J=judgment_positions(ev["l_a"], ev["l_d"], ev["rho"], alpha),
                  J_hat=judgment_positions(ev["l_a"], ev["l_d"], ev["rho"], p.alpha_hat))
    new = dict(stage=_scalar(ESCORT if escorting else CAPTURE, np.int32), r_pc=np.array(r_pc, np.float64),
               slot=np.array(slot, np.int32), c_F=c_F + dt * v_Fc,
               esc_steps=_scalar(int(ctrl["esc_steps"]) + escorting, np.int32),
               xA_prev=np.array(x_A, np.float64), ellD_prev=ell_D, g_prev=g_t, f_prev=f_t,
               x_hat=x_hat, v_hat=v_hat)
    return u_D, new, report


def _step(k0, k1, state: dict, config, p: _P, u_A=None, u_A_filter=None, noise=None) -> dict:
    if not state["alive"]:
        # A finished episode is frozen.
        return dict(state)
    n, dt = config.N, config.dt
    t = np.float64(state["step"]) * dt
    obs = state["obstacles"]
    centres = state["centres"]
    x_A, x_D = state["x_A"], state["x_D"]

    # The controller sees the positions (measured, delayed: measure), the obstacles and the areas.
    _, (sx_A, sx_D), mism = measure(config, p, int(state["step"]), state["mism"], x_A, x_D, noise)
    seen = dict(x_A=sx_A, x_D=sx_D, centres=centres, obstacles=obs, x_P=state["x_P"], x_T=state["x_T"])
    u_D, ctrl, report = dual_stage_act(config, p, seen, state["ctrl"])
    if config.inertia != "none":
        u_D = fly(config, p, mism["v_D"], u_D)
        mism = dict(mism, v_D=u_D)
    # The fence as declared this period: its centre once the capture completes in it, not the state's.
    escorting, slot, B, c_F = report["escorting"], report["slot"], report["B"], report["c_F"]
    capture_time = t if escorting and int(state["stage"]) == CAPTURE else state["capture_time"]

    # Attacker: a new heading segment whenever the current one has run out.
    att_count, att_timer = state["att_count"], state["att_timer"]
    att_vertex, att_angle = int(state["att_vertex"]), state["att_angle"]
    new_segment = escorting and bool(att_timer <= 0)
    if new_segment:
        att_timer, att_vertex, att_angle = draw_segment(k0, k1, att_count, p, n)
        att_count = (np.asarray([att_count], np.uint32) + np.uint32(1))[0]
    if escorting:
        att_timer = att_timer - dt
    if u_A is None:
        u_A = attacker_velocity(x_A, x_D, slot, escorting, B, att_vertex, att_angle, att_count, state,
                                centres, obs, p)
    u_A = np.asarray(u_A, np.float64)
    if u_A_filter is not None:
        u_A = u_A_filter(u_A, x_A, x_D, u_D)

    # Integrate (single integrators), then judge the new positions against the reported fence.
    x_A1 = x_A + dt * u_A
    x_D1 = x_D + dt * u_D
    c_F1 = c_F + dt * report["v_Fc"]
    agents = np.concatenate([x_A1[None], x_D1], axis=0)
    centres1 = obstacle_centres(obs, np.float64(int(state["step"]) + 1) * dt)
    obs_dist, obs_unit = obstacle_distance(agents, centres1, obs)
    finite = bool(np.all(np.isfinite(agents)) and np.all(np.isfinite(c_F1)))
    judged = judge_period(state, p, n, (x_A, x_D, c_F), (x_A1, x_D1, c_F1), centres1, escorting,
                          report["eps_B"], report["n_out"])
    if not finite:
        outcome, s_end = NUMERICAL_FAULT, 1.0
    elif judged["event"] is not None:
        outcome, s_end = judged["event"], judged["s"]
    elif int(state["step"]) + 1 >= config.horizon:
        outcome, s_end = TIMEOUT, 1.0
    else:
        outcome, s_end = RUNNING, 1.0
    clearance, gap = swept_minima(state, (x_A, x_D), (x_A1, x_D1), centres1, s_end)
    breached = finite and judged["breach"] is not None and judged["breach"] <= s_end
    event_time = state["event_time"] if outcome == RUNNING else t + s_end * dt

    min_J, min_J_hat = state["min_J"], state["min_J_hat"]
    if escorting:
        min_J = np.minimum(min_J, np.min(report["J"]))
        min_J_hat = np.minimum(min_J_hat, np.min(report["J_hat"]))
    min_clearance = np.minimum(state["min_clearance"], clearance) if finite else state["min_clearance"]
    min_gap = np.minimum(state["min_gap"], gap) if finite else state["min_gap"]
    speeds_A, speeds_D = state["contact_speed_A"], state["contact_speed_D"]
    if outcome == CONTACT:
        speeds_A, speeds_D = contact_speeds((x_A, x_D), (x_A1, x_D1), u_A, u_D, p.agent_radius)
    return dict(
        step=_scalar(int(state["step"]) + 1, np.int32), x_A=x_A1, x_D=x_D1, ctrl=ctrl, mism=mism, latent=None,
        latent_at=None,
        stage=_scalar(ESCORT if escorting else CAPTURE, np.int32),
        pc_events=_scalar(int(state["pc_events"]) + report["event"], np.int32),
        slot=np.array(slot, np.int32),
        esc_steps=_scalar(int(state["esc_steps"]) + escorting, np.int32),
        att_count=_scalar(att_count, np.uint32), att_timer=_scalar(att_timer, np.float64),
        att_vertex=_scalar(att_vertex, np.int32), att_angle=_scalar(att_angle, np.float64),
        **{k: state[k] for k in ("strategy", "escape_range", "speed_fraction", "headings",
                                 "x_P", "r_P", "x_T", "r_T")},
        obstacles=obs, centres=centres1,
        centres_next=obstacle_centres(obs, np.float64(int(state["step"]) + 2) * dt),
        obs_dist=obs_dist, obs_unit=obs_unit,
        alive=_scalar(outcome == RUNNING, bool), outcome=_scalar(outcome, np.int32),
        capture_time=_scalar(capture_time, np.float64), event_time=_scalar(event_time, np.float64),
        min_J=_scalar(min_J, np.float64), min_J_hat=_scalar(min_J_hat, np.float64),
        breaches=_scalar(int(state["breaches"]) + breached, np.int32),
        min_clearance=_scalar(min_clearance, np.float64), min_gap=_scalar(min_gap, np.float64),
        peak_speed=_scalar(np.maximum(state["peak_speed"], np.max(safe_norm(u_D))), np.float64),
        contact_speed_A=_scalar(speeds_A, np.float64), contact_speed_D=_scalar(speeds_D, np.float64),
    )


def step(key_words, state: dict, config, params, u_A=None, u_A_filter=None, noise=None) -> dict:
    """Advance one episode by one control period (the reference of ``sim.step``).

    Args:
      key_words: the episode key's two uint32 words (``jax.random.key_data(key)``).
      state: the current state dict (see :func:`state_from_jax`).
      config: a :class:`jaxherd.types.Config`.
      params: a :class:`jaxherd.types.Params` (jax or numpy leaves).
      u_A: the attacker's velocity this period ``[2]`` instead of its strategy's (None: the strategy).
      u_A_filter: a function ``(u_A, x_A, x_D, u_D) -> u_A`` applied to it once the defenders'
        velocities are known (e.g. :func:`no_contact`), or None.
      noise: with ``config.noise``, the period's standard normal draws ``[N + 1, 2]``
        (:func:`measure`; the oracle takes them as given, as it takes the reset's draws).

    Returns:
      The next state dict; a finished episode (``alive`` False) comes back unchanged.
    """
    k0, k1 = _key(key_words)
    with np.errstate(all="ignore"):  # IEEE semantics without warnings, as in JAX
        return _step(k0, k1, state, config, _as_params(params), u_A, u_A_filter, noise)


def rollout(key_words, state: dict, config, params, steps: int):
    """Run ``steps`` control periods from ``state``.

    Args:
      key_words: the episode key's two uint32 words.
      state: the initial state dict.
      config: a :class:`jaxherd.types.Config`.
      params: a :class:`jaxherd.types.Params` (converted to float64 once).
      steps: number of control periods.

    Returns:
      ``(final_state, states)`` with ``states[k]`` the state after ``k + 1`` periods.
    """
    k0, k1 = _key(key_words)
    p = _as_params(params)
    states = []
    with np.errstate(all="ignore"):
        for _ in range(steps):
            state = _step(k0, k1, state, config, p)
            states.append(state)
    return state, states


def summarize(state: dict, config) -> dict:
    """Reduce a state dict to the fields of :class:`jaxherd.types.Summary` (a dict)."""
    return dict(
        outcome=state["outcome"], steps=state["step"], capture_time=state["capture_time"],
        escort_time=np.float64(state["esc_steps"]) * config.dt,
        min_J=state["min_J"], min_J_hat=state["min_J_hat"], breaches=state["breaches"],
        pc_events=state["pc_events"], event_time=state["event_time"],
        min_clearance=state["min_clearance"], min_gap=state["min_gap"],
        peak_speed=state["peak_speed"], strategy=state["strategy"],
        escape_range=state["escape_range"], speed_fraction=state["speed_fraction"],
        contact_speed_A=state["contact_speed_A"], contact_speed_D=state["contact_speed_D"],
    )
