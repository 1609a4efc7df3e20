"""The names and numbers every layer shares, without JAX: outcome, strategy and
obstacle-kind names and codes, the parameters' names and defaults, and the
Theorem 3 beacon speed bound.

:mod:`jaxherd.types` re-exports them beside the structures they index; the
statistics and plots of a finished sweep (:mod:`jaxherd.stats`,
:mod:`jaxherd.plots`) import them from here, so drawing a heatmap loads
neither JAX nor optax.
"""

from __future__ import annotations

import math
from typing import NamedTuple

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

STRATEGIES = ("paper", "vertex", "otp", "dash", "feint", "goal", "wander")
"""Attacker strategy names; a strategy code is the index into this tuple."""

PAPER, VERTEX, OTP, DASH, FEINT, GOAL, WANDER = range(7)

GENERAL_STRATEGIES = tuple(name for name in STRATEGIES if name != "wander")
"""The strategies the general step compiles (the default ``Config.strategies``): all but
``wander``, which a run adds where it is drawn (:func:`jaxherd.batch.run_config`), so the
general step's program, and so its bits, are those from before ``wander`` existed."""

OBSTACLE_KINDS = ("static", "sine", "bounce", "waypoint")
"""Obstacle motion kinds; ``Obstacles.kind`` is the index into this tuple."""

STATIC, SINE, BOUNCE, WAYPOINT = range(4)

CONTROLLERS = ("corrected", "printed")
PPC_LAWS = ("standard", "inverse")
ABLATIONS = ("e_h_sign", "gv_axis", "ellD_sign", "fence_ff", "ppc_law", "protected_sign", "signed_distances")
"""Corrections of the corrected controller that ``Config.ablate`` can remove, one at a time
(:mod:`jaxherd.escort`)."""
ASSIGNMENTS = ("auto", "exact", "hungarian")
INERTIA = ("none", "accel", "lag")
"""``Config.inertia`` (:mod:`jaxherd.mismatch`): single integrators; the acceleration limit; the lag
(then the limit)."""
NOISE_LAWS = ("hash", "rotation", "normal")
"""``Config.latent_noise_law`` (:func:`jaxherd.mismatch.sensing_noise`): how a noise block's latent
coordinates draw its noise: anew for a new value, turned continuously with it, or (blocks of one
period) the noise's own normals."""
ESTIMATORS = ("none", "alpha_beta")
"""``Config.estimator``: the dual-stage controller's finite difference of the attacker's position; the
α-β filter."""


class Parameter(NamedTuple):
    """One parameter, one row: every fact jaxherd keeps about it (:data:`PARAMETERS`).

    Attributes:
      name: as specs, ``--set``, :func:`jaxherd.types.make_params` and the tables give it.
      default: a number or a pair (``vector``: [x, y]; ``range`` and ``count``: [lo, hi]);
        for a static field, its :class:`jaxherd.types.Config` default.
      low, high, closed: the allowed values of a number (of each end of a pair):
        ``closed`` says which ends are allowed, ``"()"``, ``"[)"``, ``"(]"`` or ``"[]"``.
      unit: SI; ``1`` a ratio, share or flag, ``gain`` a controller gain
        (docs/controller.md), ``count`` a whole number.
      owner: ``design``, ``controller``, ``attacker``, ``world`` (both worlds),
        ``paper world``, ``random world`` or ``run``.
      shape: ``number``; ``vector`` (a pair [x, y]); ``range`` (a number or a pair
        [lo, hi], drawn per episode); ``count`` (a range of whole numbers); every
        one of them traced. ``static``: a :class:`jaxherd.types.Config` field, each
        value compiling its own step.
      doc: what it is, in one line.
      label: its axis label in a plot (matplotlib mathtext); empty: the name.
      choices: the values a static choice may take (``low`` and ``high`` unused).
    """

    name: str
    default: object
    low: float
    high: float
    closed: str
    unit: str
    owner: str
    shape: str
    doc: str
    label: str = ""
    choices: tuple = ()

    @property
    def traced(self) -> bool:
        return self.shape != "static"

    def allowed(self) -> str:
        """The allowed values in interval notation (or the choices)."""
        if self.choices:
            return ", ".join(repr(c) for c in self.choices)
        if self.shape == "vector":
            return "finite [x, y]"
        low, high = (str(v) if isinstance(v, int) else f"{v:g}" for v in (self.low, self.high))
        return f"{self.closed[0]}{low}, {high}{self.closed[1]}"


_INF = math.inf
_ROWS = [
    # name, default, low, high, closed, unit, owner, shape, doc[, label]
    ("V_A", 1.2, 0.0, _INF, "()", "m/s", "design", "number", "attacker speed bound",
     r"attacker speed $\bar V_A$ [m/s]"),
    ("V_D", 3.0, 0.0, _INF, "()", "m/s", "design", "number", "defender speed bound (above V_A)",
     r"defender speed $\bar V_D$ [m/s]"),
    ("alpha_hat", 0.65, 0.0, 1.0, "()", "1", "design", "number", "design speed ratio (above V_A / V_D)",
     r"design speed ratio $\hat\alpha_V$"),
    ("K_p", 2.0, 0.0, _INF, "()", "1", "design", "number", "zoom factor of the extended pursuit circle",
     r"zoom factor $K_p$"),
    ("eps_P", 0.5, 0.0, _INF, "()", "m", "design", "number", "pursuit-circle radius",
     r"pursuit-circle radius $\epsilon_P$ [m]"),
    ("kappa", 1.0, 0.0, _INF, "()", "1/s", "controller", "number", "prescribed-performance decay rate"),
    ("K_inf", 0.8, 0.0, 1.0, "()", "1", "controller", "number", "terminal funnel width"),
    ("K_delta", 0.5, 0.0, 1.0, "()", "1", "controller", "number", "split of the vertical tolerance"),
    ("K_a", 4.0, 0.0, _INF, "()", "gain", "controller", "number", "capture attraction gain"),
    ("K_r", 1.0, 0.0, _INF, "[)", "gain", "controller", "number", "capture obstacle-repulsion gain"),
    ("Gamma_cap", 8.0, 0.0, _INF, "()", "m", "controller", "number", "capture obstacle-repulsion range"),
    ("K_int", 2.0, 0.0, _INF, "[)", "gain", "controller", "number", "inter-defender repulsion gain"),
    ("Gamma_int", 1.0, 0.0, _INF, "()", "m", "controller", "number", "inter-defender repulsion range"),
    ("capture_tol", 0.15, 0.0, _INF, "()", "m", "controller", "number",
     "capture complete: every defender this close to its target"),
    ("K_h", 3.0, 0.0, _INF, "()", "gain", "controller", "number", "game-layer horizontal gain"),
    ("K_v", 3.0, 0.0, _INF, "()", "gain", "controller", "number", "game-layer vertical gain"),
    ("K_Ta", 0.1, 0.0, _INF, "[)", "gain", "controller", "number", "plan-layer attraction to the safe area"),
    ("K_Pr", 200.0, 0.0, _INF, "[)", "gain", "controller", "number",
     "plan-layer repulsion from the protected area"),
    ("K_r_ect", 10.0, 0.0, _INF, "[)", "gain", "controller", "number", "plan-layer obstacle repulsion gain"),
    ("Gamma_ect", 8.0, 0.0, _INF, "()", "m", "controller", "number", "plan-layer obstacle-repulsion range"),
    ("agent_radius", 0.1, 0.0, _INF, "()", "m", "world", "number",
     "radius of every agent (contact and collision)"),
    ("R_e", 0.8, 0.0, _INF, "()", "m", "attacker", "range", "attacker's escape range",
     r"escape range $R_e$ [m]"),
    ("att_speed", 1.0, 0.0, 3.0, "(]", "1", "attacker", "range",
     "attacker speed as a multiple of V_A (above 1: faster than the design assumed)",
     r"attacker speed / $\bar V_A$"),
    ("hold_min", 0.5, 0.0, _INF, "()", "s", "attacker", "number",
     "attacker breakthrough heading held for at least this long"),
    ("hold_max", 2.0, 0.0, _INF, "()", "s", "attacker", "number", "... and at most this long"),
    ("vertex_prob", 0.5, 0.0, 1.0, "[]", "1", "attacker", "number",
     "share of breakthrough headings aimed at a fence vertex"),
    ("att_avoid_range", 1.0, 0.0, _INF, "()", "m", "attacker", "number",
     "attacker's obstacle-avoidance range"),
    ("wander_lean", 0.25, 0.0, _INF, "[)", "1", "attacker", "number",
     "wander strategy: weight of its heading added to its evasion direction while it evades"),
    ("x_P", (5.0, 20.0), -_INF, _INF, "()", "m", "paper world", "vector", "protected-area centre"),
    ("r_P", 3.0, 0.0, _INF, "()", "m", "world", "range", "protected-area radius"),
    ("x_T", (20.0, 20.0), -_INF, _INF, "()", "m", "paper world", "vector", "safe-area centre"),
    ("r_T", 2.5, 0.0, _INF, "()", "m", "world", "range", "safe-area radius"),
    ("beacon_speed", 1.0, 0.0, _INF, "[)", "1", "controller", "number",
     "beacon speed as a fraction of the Theorem-3 bound", r"beacon speed / $\bar V_B$"),
    ("beacon_speed_abs", 0.0, 0.0, _INF, "[)", "m/s", "controller", "number",
     "beacon speed in m/s; used instead when > 0", "beacon speed [m/s]"),
    ("obstacle_jitter", 0.5, 0.0, _INF, "[)", "m", "paper world", "number",
     "obstacle centres jittered by +- this per axis"),
    ("random_phase", 1.0, 0.0, 1.0, "[]", "1", "paper world", "number",
     "1 draws the moving obstacles' phases, 0 keeps them"),
    *((f"w_{name}", float(name == "paper"), 0.0, _INF, "[)", "1", "attacker", "number",
       f"weight of the {name} strategy (the weights are normalised at reset)") for name in STRATEGIES),
    ("arena_lo", (-5.0, -5.0), -_INF, _INF, "()", "m", "random world", "vector",
     "lower-left corner of the arena"),
    ("arena_hi", (30.0, 30.0), -_INF, _INF, "()", "m", "random world", "vector",
     "upper-right corner of the arena"),
    ("P_dist", (0.0, 5.0), 0.0, _INF, "[)", "m", "random world", "range",
     "protected-area centre from the arena centre"),
    ("P_bearing", (0.0, 6.283185307179586), -_INF, _INF, "()", "rad", "random world", "range",
     "... at this bearing"),
    ("T_dist", (12.0, 16.0), 0.0, _INF, "()", "m", "random world", "range",
     "safe-area centre from the protected-area centre"),
    ("T_bearing", (-0.7853981633974483, 0.7853981633974483), -_INF, _INF, "()", "rad", "random world",
     "range", "... at this bearing from the direction to the arena centre"),
    ("A_dist", (12.0, 18.0), 0.0, _INF, "()", "m", "random world", "range",
     "attacker start from the protected-area centre"),
    ("A_bearing", (1.5707963267948966, 4.71238898038469), -_INF, _INF, "()", "rad", "random world", "range",
     "... at this bearing from the direction to the safe area"),
    ("D_ring", (4.0, 5.5), 0.0, _INF, "()", "m", "random world", "range",
     "defender ring radius around the protected-area centre"),
    ("D_jitter", 0.3, 0.0, _INF, "[)", "rad", "random world", "number",
     "defender bearings jittered by +- this on the ring"),
    ("D_box_prob", 0.25, 0.0, 1.0, "[]", "1", "random world", "number",
     "probability of defender starts uniform in a box instead of a ring"),
    ("D_box", 6.0, 0.0, _INF, "()", "m", "random world", "number",
     "half-width of that box, centred on the protected area"),
    ("n_static", (2.0, 4.0), 0.0, _INF, "[)", "count", "random world", "count", "static obstacles"),
    ("n_sine", (0.0, 2.0), 0.0, _INF, "[)", "count", "random world", "count",
     "sinusoidal back-and-forth obstacles"),
    ("n_bounce", (0.0, 1.0), 0.0, _INF, "[)", "count", "random world", "count",
     "constant-velocity obstacles bouncing off the arena walls"),
    ("n_waypoint", (0.0, 1.0), 0.0, _INF, "[)", "count", "random world", "count",
     "obstacles cycling through random waypoints"),
    ("r_static", (0.6, 1.4), 0.0, _INF, "()", "m", "random world", "range", "static obstacle radius"),
    ("r_moving", (0.4, 0.8), 0.0, _INF, "()", "m", "random world", "range", "moving obstacle radius"),
    ("sine_amp", (1.0, 3.0), 0.0, _INF, "()", "m", "random world", "range", "sinusoidal amplitude"),
    ("v_sine", (0.1, 0.4), 0.0, _INF, "[)", "m/s", "random world", "range",
     "peak speed of a sinusoidal obstacle"),
    ("v_bounce", (0.1, 0.4), 0.0, _INF, "[)", "m/s", "random world", "range", "speed of a bouncing obstacle"),
    ("v_waypoint", (0.1, 0.4), 0.0, _INF, "[)", "m/s", "random world", "range",
     "speed of a waypoint obstacle"),
    ("obs_gap", 0.5, 0.0, _INF, "[)", "m", "random world", "number",
     "smallest gap between an obstacle and a start, an area or another obstacle"),
    # Model mismatch (jaxherd.mismatch); each is read only where its Config switch is on.
    ("sense_sigma", 0.0, 0.0, _INF, "[)", "m", "world", "number",
     "standard deviation of the position error the controller sees (with noise = true)",
     r"sensing noise $\sigma$ [m]"),
    ("delay", 0.0, 0.0, 1000.0, "[]", "count", "world", "number",
     "control periods between measuring and acting (a whole number, at most delay_max)",
     "delay [periods]"),
    ("accel_max", 0.0, 0.0, _INF, "[)", "m/s^2", "world", "number",
     "defenders' acceleration limit (inertia accel: > 0; lag: 0 is none)",
     r"acceleration limit [m/s$^2$]"),
    ("lag_tau", 0.2, 0.0, _INF, "()", "s", "world", "number",
     "time constant of the defenders' velocity lag (inertia = lag)", r"lag $\tau$ [s]"),
    ("ab_alpha", 0.5, 0.0, 1.0, "(]", "1", "controller", "number",
     "alpha-beta filter's position gain (estimator = alpha_beta)"),
    ("ab_beta", 0.1, 0.0, 2.0, "()", "1", "controller", "number",
     "alpha-beta filter's velocity gain (estimator = alpha_beta)"),
    # Static: the jaxherd.types.Config fields a spec or the command line sets.
    ("N", 3, 3, 8, "[]", "count", "design", "static", "number of defenders (fence sides)", "defenders N"),
    ("horizon", 4000, 1, 2**24, "[]", "count", "run", "static", "control periods simulated"),
    ("dt", 0.05, 0.0, _INF, "()", "s", "run", "static", "control period (at most eps_P / V_A)"),
    ("delay_max", 0, 0, 1000, "[]", "count", "world", "static",
     "the largest delay the observation buffer holds (0: no buffer)"),
]
_CHOICES = [
    # name, default, choices, owner, doc
    ("controller", "corrected", CONTROLLERS, "controller",
     "the corrected controller (docs/controller.md) or the game and plan layers as printed"),
    ("ppc_law", None, (None, *PPC_LAWS), "controller",
     "prescribed-performance law; None: standard for the corrected controller, inverse for the printed"),
    ("assignment", "auto", ASSIGNMENTS, "controller",
     "defender-to-target assignment; auto: exact for N <= 6, Hungarian beyond"),
    ("ablate", "", ("", *ABLATIONS), "controller", "one correction removed from the corrected controller"),
    ("noise", False, (False, True), "world",
     "the controller sees positions with Gaussian error of sense_sigma"),
    ("inertia", "none", INERTIA, "world",
     "defenders' dynamics: single integrators, the acceleration limit, or the lag then the limit"),
    ("estimator", "none", ESTIMATORS, "controller",
     "attacker velocity for the dual-stage controller: finite difference or alpha-beta filter"),
]

PARAMETERS = (
    *(Parameter(*row) for row in _ROWS),
    *(Parameter(name, default, 0.0, 0.0, "", "", owner, "static", doc, choices=choices)
      for name, default, choices, owner, doc in _CHOICES),
)
"""Every parameter, one row each: the defaults (:data:`PARAM_DEFAULTS`, the
:class:`jaxherd.types.Config` defaults), the checks (:mod:`jaxherd.validate`),
the plot labels (:mod:`jaxherd.plots`), the command line's help and the table of
docs/model.md (:func:`parameter_table`, which a test holds to it) come from
here. Adding a parameter is adding its row, and the code that reads it."""

PARAMETER = {p.name: p for p in PARAMETERS}
""":data:`PARAMETERS` by name."""

CONTROLLER_KEYS = tuple(p.name for p in PARAMETERS if p.owner == "controller" and p.shape == "static")
"""The static settings that choose the controller or one of its variants (``controller``,
``ppc_law``, ``assignment``, ``ablate``): as sweep axes they are the controllers compared,
not key axes, so the controllers of one point meet the same episodes."""

PARAM_DEFAULTS = {p.name: p.default for p in PARAMETERS if p.traced}
"""The traced parameters' defaults, by name (Table I and docs/controller.md for the paper world, a
moderate random world for :func:`jaxherd.worlds.sample_world`)."""

STATIC_DEFAULTS = {p.name: p.default for p in PARAMETERS if not p.traced}
"""The :class:`jaxherd.types.Config` defaults of the static parameters."""

VECTOR_PARAMS = tuple(p.name for p in PARAMETERS if p.shape == "vector")
"""Fields that are a pair [x, y]."""

RANGE_PARAMS = tuple(p.name for p in PARAMETERS if p.shape in ("range", "count"))
"""Fields drawn per episode: a number (fixed) or a pair [lo, hi] (uniform in
between); a leaf is ``[]`` or ``[2]``. Each episode's draw lives in its State."""

COUNT_PARAMS = tuple(p.name for p in PARAMETERS if p.shape == "count")
"""Range fields whose values must be whole numbers."""


def parameter_table() -> str:
    """The parameter table of docs/model.md, in markdown, from :data:`PARAMETERS`."""
    lines = ["| name | default | allowed | unit | traced | owner | what |", "|---|---|---|---|---|---|---|"]
    for p in PARAMETERS:
        default = list(p.default) if isinstance(p.default, tuple) else p.default
        lines.append(f"| `{p.name}` | `{default!r}` | {p.allowed()} | {p.unit} | "
                     f"{'yes' if p.traced else 'static'} | {p.owner} | {p.doc} |")
    return "\n".join(lines)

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
