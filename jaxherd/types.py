"""The four structures of a simulation: static ``Config``, traced ``Params``,
the per-episode ``State`` and the episode ``Summary``.

``Config`` is hashable and small: a new value compiles a new function.
``Params`` is a pytree of arrays: a new value never recompiles, and a sweep
vmaps over it.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxherd.constants import (  # noqa: F401  (re-exported: the names beside the structures they index)
    ABLATIONS,
    ASSIGNMENTS,
    BOUNCE,
    BREACH,
    CAPTURE,
    COLLISION,
    CONTACT,
    CONTROLLERS,
    COUNT_PARAMS,
    DASH,
    ESCORT,
    FEINT,
    GENERAL_STRATEGIES,
    GOAL,
    INTRUSION,
    NOISE_LAWS,
    NUMERICAL_FAULT,
    OBSTACLE_KINDS,
    OTP,
    OUTCOMES,
    PAPER,
    PARAM_DEFAULTS,
    PARAM_NAMES,
    PARAMETER,
    PPC_LAWS,
    RANGE_PARAMS,
    RUNNING,
    SINE,
    STATIC,
    STATIC_DEFAULTS,
    STRATEGIES,
    SUCCESS,
    TIMEOUT,
    VECTOR_PARAMS,
    VERTEX,
    WANDER,
    WAYPOINT,
    WEIGHT_PARAMS,
    strategy_weights,
)


@dataclasses.dataclass(frozen=True)
class Config:
    """Static settings: each distinct value compiles its own function.

    Attributes:
      N: number of defenders (fence sides), N >= 3.
      M: number of obstacle slots (unused slots are masked out).
      horizon: number of control periods simulated.
      dt: control period [s].
      controller: a registered controller (:func:`jaxherd.controllers.get`: a name or an
        import path ``module:attr``). ``"dual_stage"`` and ``"corrected"`` are the paper's
        controller with fixes 1-6 of docs/controller.md (repulsive protected area),
        ``"printed"`` its game and plan layers exactly as printed.
      ppc_law: ``"standard"`` prescribed-performance feedback ``-K eps s`` or
        ``"inverse"`` (the exact inversion of eps_dot = -K eps, which has the
        vanishing factor atanh(r)(1 - r^2)); ``None`` picks standard for the
        corrected controller and inverse for the printed one.
      assignment: ``"auto"`` (exact enumeration for N <= 6, Hungarian beyond),
        ``"exact"`` or ``"hungarian"``.
      ablate: ``""`` (the corrected controller) or one of :data:`ABLATIONS`: the
        corrected controller with that one correction removed (for ablation studies).
      strategies: the attacker strategies the step evaluates (a subset of
        :data:`STRATEGIES`, in its order); default :data:`GENERAL_STRATEGIES` (all but
        ``wander``, added by :func:`jaxherd.batch.run_config` where it is drawn).
      obstacle_kinds: the obstacle motions the step evaluates (a subset of
        :data:`OBSTACLE_KINDS`, in its order); default all.
      noise: the controller sees positions with Gaussian error of ``sense_sigma``
        (:mod:`jaxherd.mismatch`).
      delay_max: the largest ``delay`` (periods) the observation buffer holds; 0: no buffer.
      inertia: ``"none"`` (single integrators), ``"accel"`` (the acceleration limit
        ``accel_max``) or ``"lag"`` (the first-order lag ``lag_tau``, then the limit).
      estimator: ``"none"`` (the dual-stage controller differentiates the attacker's
        position once a period) or ``"alpha_beta"`` (an α-β filter on it).
      latent_draws: how many of the attacker's counter-based heading-segment draws (3 a
        segment, counters ``0 .. latent_draws - 1``) come from ``State.latent`` instead of
        the hash (subset simulation: :class:`jaxherd.splitting.episodes.LatentEpisodes`);
        0 (the default) compiles the step without it. ``State.latent`` starts as the
        hash's own draws, so only a state given other values there steps differently.
      latent_noise_blocks: how many blocks of ``latent_noise_period`` periods draw their
        sensing noise from a key made of the episode key and one latent coordinate
        each (``Mismatch.latent``, :func:`jaxherd.mismatch.noise_key`), the periods past
        them from the key alone; needs ``noise``. 0 (the default) compiles the step
        without it. ``Mismatch.latent`` starts as standard normals from the key, so a
        state given no other values draws i.i.d. Gaussian noise, as without it.
      latent_noise_period: the length of a noise block [periods], >= 1.
      latent_noise_law: how a block's coordinates draw its noise: ``"hash"`` (a new
        value, new noise), ``"rotation"`` (the noise turns with it, continuously) or
        ``"normal"`` (blocks of one period: ``Mismatch.latent`` ``[blocks, N + 1, 2]`` holds
        the noise's own normals; :func:`jaxherd.mismatch.sensing_noise`).
      latent_layout: a :class:`jaxherd.splitting.episodes.LatentEpisodes` of the paper
        world draws the obstacles' layout from its latent vector, not from the key
        (the step is the same either way).

    Each mismatch switch off (the defaults) compiles the step without it.

    ``strategies`` and ``obstacle_kinds`` specialise the step to what a run
    can draw; :func:`jaxherd.batch.specialised_config` derives them from the
    parameters and the world (the sweep planner, ``run_cell`` and the
    single-episode programs call it), never the user.
    """

    N: int = STATIC_DEFAULTS["N"]
    M: int = 8  # set by the scenario (its obstacle slots), not a parameter
    horizon: int = STATIC_DEFAULTS["horizon"]
    dt: float = STATIC_DEFAULTS["dt"]
    controller: str = STATIC_DEFAULTS["controller"]
    ppc_law: str | None = STATIC_DEFAULTS["ppc_law"]
    assignment: str = STATIC_DEFAULTS["assignment"]
    ablate: str = STATIC_DEFAULTS["ablate"]
    strategies: tuple = GENERAL_STRATEGIES
    obstacle_kinds: tuple = OBSTACLE_KINDS
    noise: bool = STATIC_DEFAULTS["noise"]
    delay_max: int = STATIC_DEFAULTS["delay_max"]
    inertia: str = STATIC_DEFAULTS["inertia"]
    estimator: str = STATIC_DEFAULTS["estimator"]
    latent_draws: int = 0
    latent_noise_blocks: int = 0
    latent_noise_period: int = 20
    latent_noise_law: str = "hash"
    latent_layout: bool = False

    def __post_init__(self):
        if self.N < 3:
            raise ValueError(f"N must be >= 3 (a fence needs three sides), got {self.N}")
        if self.M < 0:
            raise ValueError(f"M must be >= 0, got {self.M}")
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")
        if not self.dt > 0:
            raise ValueError(f"dt must be > 0, got {self.dt}")
        from jaxherd import controllers  # the registry imports this module
        from jaxherd.validate import ConfigError

        try:
            controllers.get(self.controller)
        except ConfigError as err:  # in Config's words, as its other checks
            raise ConfigError(str(err).removeprefix("controller: "), err.arguments) from None
        if self.ppc_law is not None and self.ppc_law not in PPC_LAWS:
            raise ValueError(f"ppc_law must be one of {PPC_LAWS}, got {self.ppc_law!r}")
        if self.assignment not in ASSIGNMENTS:
            raise ValueError(f"assignment must be auto, exact or hungarian, got {self.assignment!r}")
        if self.ablate and (self.ablate not in ABLATIONS or self.variant != "corrected"):
            raise ValueError(f"ablate must be one of {ABLATIONS}, with the corrected controller, "
                             f"got {self.ablate!r} with {self.controller!r}")
        if not isinstance(self.noise, bool):
            raise ValueError(f"noise must be true or false, got {self.noise!r}")
        low, high = PARAMETER["delay_max"].low, PARAMETER["delay_max"].high
        if isinstance(self.delay_max, bool) or not isinstance(self.delay_max, int) \
                or not low <= self.delay_max <= high:
            raise ValueError(f"delay_max must be an integer in [{low}, {high}], got {self.delay_max!r}")
        if isinstance(self.latent_draws, bool) or not isinstance(self.latent_draws, int) \
                or self.latent_draws < 0:
            raise ValueError(f"latent_draws must be an integer >= 0, got {self.latent_draws!r}")
        for field, least in (("latent_noise_blocks", 0), ("latent_noise_period", 1)):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, int) or value < least:
                raise ValueError(f"{field} must be an integer >= {least}, got {value!r}")
        if not isinstance(self.latent_layout, bool):
            raise ValueError(f"latent_layout must be true or false, got {self.latent_layout!r}")
        if self.latent_noise_law not in NOISE_LAWS:
            raise ValueError(f"latent_noise_law must be one of {NOISE_LAWS}, got {self.latent_noise_law!r}")
        if self.latent_noise_law == "normal" and self.latent_noise_blocks and self.latent_noise_period != 1:
            raise ValueError(f"latent_noise_law 'normal' needs blocks of one period, "
                             f"got latent_noise_period={self.latent_noise_period}")
        if self.latent_noise_blocks and not self.noise:
            raise ValueError(f"latent_noise_blocks needs noise, got {self.latent_noise_blocks} without it")
        for field in ("inertia", "estimator"):
            if getattr(self, field) not in PARAMETER[field].choices:
                raise ValueError(f"{field} must be one of {PARAMETER[field].choices}, "
                                 f"got {getattr(self, field)!r}")
        for field, names in (("strategies", STRATEGIES), ("obstacle_kinds", OBSTACLE_KINDS)):
            value = getattr(self, field)
            if not value or tuple(n for n in names if n in value) != value:
                raise ValueError(f"{field} must be a non-empty subset of {names} in that order, "
                                 f"got {value!r}")

    @property
    def mismatch(self) -> bool:
        """Any mismatch switched on (the theorems assume none)."""
        return self.noise or self.delay_max > 0 or self.inertia != "none"

    @property
    def observes(self) -> bool:
        """The controller's observation passes through noise or delay (:func:`jaxherd.sim.observe`)."""
        return self.noise or self.delay_max > 0

    @property
    def variant(self) -> str:
        """The dual-stage variant: ``"printed"`` for that controller, else ``"corrected"``."""
        return "printed" if self.controller == "printed" else "corrected"

    @property
    def law(self) -> str:
        if self.ppc_law is not None:
            return self.ppc_law
        return "standard" if self.variant == "corrected" else "inverse"

    @property
    def exact_assignment(self) -> bool:
        if self.assignment == "auto":
            return self.N <= 6
        return self.assignment == "exact"


class Params(NamedTuple):
    """Traced design and scenario parameters (every leaf an array).

    Scalars unless noted; units SI. Defaults are Table I and docs/controller.md for
    the paper world, and a moderate random world for ``sample_world``. A field
    marked RANGE (:data:`RANGE_PARAMS`) is a number or a pair [lo, hi]: each
    episode draws its value uniformly from it at reset and keeps it in its
    State, so the step never reads a range.
    """

    V_A: jax.Array  # attacker speed bound
    V_D: jax.Array  # defender speed bound
    alpha_hat: jax.Array  # design speed ratio, in (V_A / V_D, 1)
    K_p: jax.Array  # zoom factor of the extended pursuit circle, > 1
    eps_P: jax.Array  # pursuit-circle radius
    kappa: jax.Array  # prescribed-performance decay rate
    K_inf: jax.Array  # terminal funnel width, in (0, 1)
    K_delta: jax.Array  # split of the vertical tolerance, in (0, 1)
    K_a: jax.Array  # capture attraction gain
    K_r: jax.Array  # capture obstacle-repulsion gain
    Gamma_cap: jax.Array  # capture obstacle-repulsion range
    K_int: jax.Array  # inter-defender repulsion gain
    Gamma_int: jax.Array  # inter-defender repulsion range
    capture_tol: jax.Array  # capture complete: every defender this close to its target
    K_h: jax.Array  # game-layer horizontal gain
    K_v: jax.Array  # game-layer vertical gain
    K_Ta: jax.Array  # plan-layer attraction to the safe area
    K_Pr: jax.Array  # plan-layer repulsion from the protected area
    K_r_ect: jax.Array  # plan-layer obstacle repulsion gain
    Gamma_ect: jax.Array  # plan-layer obstacle-repulsion range
    agent_radius: jax.Array  # radius of every agent (contact and collision)
    R_e: jax.Array  # attacker's escape range; RANGE: drawn per episode
    att_speed: jax.Array  # attacker speed as a fraction of V_A; RANGE
    hold_min: jax.Array  # attacker breakthrough heading held for at least ...
    hold_max: jax.Array  # ... and at most this long [s]
    vertex_prob: jax.Array  # share of breakthrough headings aimed at a fence vertex
    att_avoid_range: jax.Array  # attacker's obstacle-avoidance range
    wander_lean: jax.Array  # wander strategy: its heading's weight added to the evasion while it evades
    x_P: jax.Array  # [2] protected-area centre (paper world)
    r_P: jax.Array  # protected-area radius; RANGE
    x_T: jax.Array  # [2] safe-area centre (paper world)
    r_T: jax.Array  # safe-area radius; RANGE
    beacon_speed: jax.Array  # beacon speed as a fraction of the Theorem-3 bound
    beacon_speed_abs: jax.Array  # beacon speed in m/s; used instead when > 0
    obstacle_jitter: jax.Array  # paper world: obstacle centres jittered by +- this per axis
    random_phase: jax.Array  # paper world: 1.0 draws moving-obstacle phases, 0.0 keeps them
    weights: jax.Array  # [S] attacker strategy weights in STRATEGIES order (w_<name>; normalised at reset)
    # Random world (jaxherd.worlds.sample_world); bearings in radians.
    arena_lo: jax.Array  # [2] lower-left corner of the arena
    arena_hi: jax.Array  # [2] upper-right corner of the arena
    P_dist: jax.Array  # RANGE: protected-area centre from the arena centre
    P_bearing: jax.Array  # RANGE: ... at this bearing
    T_dist: jax.Array  # RANGE: safe-area centre from the protected-area centre
    T_bearing: jax.Array  # RANGE: ... at this bearing from the direction to the arena centre
    A_dist: jax.Array  # RANGE: attacker start from the protected-area centre
    A_bearing: jax.Array  # RANGE: ... at this bearing from the direction to the safe area
    D_ring: jax.Array  # RANGE: defender ring radius around the protected-area centre
    D_jitter: jax.Array  # defender bearings jittered by +- this on the ring
    D_box_prob: jax.Array  # probability of defender starts uniform in a box instead of a ring
    D_box: jax.Array  # half-width of that box, centred on the protected area
    n_static: jax.Array  # RANGE (whole numbers): static obstacles
    n_sine: jax.Array  # RANGE: sinusoidal back-and-forth obstacles
    n_bounce: jax.Array  # RANGE: constant-velocity obstacles bouncing off the arena walls
    n_waypoint: jax.Array  # RANGE: obstacles cycling through random waypoints
    r_static: jax.Array  # RANGE: static obstacle radius
    r_moving: jax.Array  # RANGE: moving obstacle radius
    sine_amp: jax.Array  # RANGE: sinusoidal amplitude [m]
    v_sine: jax.Array  # RANGE: peak speed of a sinusoidal obstacle
    v_bounce: jax.Array  # RANGE: speed of a bouncing obstacle
    v_waypoint: jax.Array  # RANGE: speed of a waypoint obstacle
    obs_gap: jax.Array  # smallest gap between an obstacle and a start, an area or another obstacle
    # Model mismatch (jaxherd.mismatch), read only where Config switches it on.
    sense_sigma: jax.Array  # [m] standard deviation of the position error the controller sees
    delay: jax.Array  # [periods] age of the observation the controller acts on (<= Config.delay_max)
    accel_max: jax.Array  # [m/s^2] the defenders' acceleration limit (0 with the lag: none)
    lag_tau: jax.Array  # [s] time constant of the defenders' velocity lag
    ab_alpha: jax.Array  # alpha-beta filter: position gain
    ab_beta: jax.Array  # ... and velocity gain
    # Controllers' own parameters, {"<controller>.<name>": array} as in a spec; the running
    # controller sees its own as params.ctrl[<name>] (jaxherd.sim.controller_params).
    ctrl: dict = {}  # noqa: RUF012  (a NamedTuple default: never mutated)


def pack_params(values: dict) -> Params:
    """:class:`Params` from a value for every name of :data:`PARAM_NAMES` (arrays,
    with any leading batch axes); the strategy weights are stacked on the last axis,
    and the controllers' own parameters (``<controller>.<param>``) go to ``ctrl``."""
    weights = jnp.stack([jnp.asarray(values[w]) for w in WEIGHT_PARAMS], axis=-1)
    return Params(**{k: values[k] for k in Params._fields if k not in ("weights", "ctrl")}, weights=weights,
                  ctrl={k: values[k] for k in values if "." in k})


def make_params(dtype=jnp.float32, **overrides) -> Params:
    """Build ``Params`` from the defaults, with ``overrides`` by name (:data:`PARAM_NAMES`,
    or a controller's ``<controller>.<param>``: ``Params.ctrl``).

    Raises:
      TypeError: on an unknown name.
    """
    unknown = {k for k in overrides if "." not in k} - set(PARAM_NAMES)
    if unknown:
        raise TypeError(f"unknown parameter(s): {', '.join(sorted(unknown))}")
    values = {**PARAM_DEFAULTS, **overrides}
    return pack_params({k: jnp.asarray(v, dtype) for k, v in values.items()})


class Obstacles(NamedTuple):
    """M circular obstacle slots, each of one motion ``kind`` (OBSTACLE_KINDS).

    Every centre is a closed-form function of t (:func:`jaxherd.world.obstacle_centres`):
    ``static`` c0; ``sine`` c0 + amp sin(omega t + phase); ``bounce`` c0 + vel t
    folded back into [box_lo, box_hi] (reflection off the arena walls);
    ``waypoint`` the closed polygon through ``waypoints`` traversed at ``speed``
    from the first waypoint. Fields a kind does not use are zero; unused slots
    have ``mask = False``.
    """

    c0: jax.Array  # [M, 2]
    amp: jax.Array  # [M, 2]
    omega: jax.Array  # [M]
    phase: jax.Array  # [M]
    radius: jax.Array  # [M]
    mask: jax.Array  # [M] bool
    kind: jax.Array  # [M] int32 index into OBSTACLE_KINDS
    vel: jax.Array  # [M, 2] bounce velocity
    box_lo: jax.Array  # [M, 2] bounce range of the centre (the arena less the radius)
    box_hi: jax.Array  # [M, 2]
    waypoints: jax.Array  # [M, K, 2]
    arc: jax.Array  # [M, K + 1] arc length to each waypoint; the loop's length last
    speed: jax.Array  # [M] waypoint speed


class State(NamedTuple):
    """Everything one episode carries from one control period to the next: the world's
    fields, the controller's own state (``ctrl``) and what the world keeps of its reports
    (``stage``, ``slot``, the counters keyed on the reported phase)."""

    step: jax.Array  # int32, control periods simulated
    x_A: jax.Array  # [2] attacker
    x_D: jax.Array  # [N, 2] defenders
    ctrl: Any  # the controller's state (a pytree: jaxherd.controllers.dual_stage.DualStageState, ...)
    stage: jax.Array  # int32, CAPTURE or ESCORT: the reported phase (or the defenders' first surround)
    pc_events: jax.Array  # int32, the reported events so far (dual stage: pursuit-circle updates)
    slot: jax.Array  # [N] int32, the reported guards: defender i's edge of the set (-1 before any report)
    esc_steps: jax.Array  # int32, control periods in the escort stage so far
    att_count: jax.Array  # uint32, attacker heading segments drawn
    att_timer: jax.Array  # time left on the current heading segment
    att_vertex: jax.Array  # int32, aimed fence vertex, or -1 for a free heading
    att_angle: jax.Array  # free heading angle
    strategy: jax.Array  # int32 attacker strategy, index into STRATEGIES
    escape_range: jax.Array  # the attacker's R_e this episode
    speed_fraction: jax.Array  # the attacker's speed as a fraction of V_A this episode
    headings: jax.Array  # [2] dash heading (0); feint alternates between 0 and 1 [rad]
    x_P: jax.Array  # [2] protected-area centre
    r_P: jax.Array  # protected-area radius
    x_T: jax.Array  # [2] safe-area centre
    r_T: jax.Array  # safe-area radius
    obstacles: Obstacles
    centres: jax.Array  # [M, 2] obstacle centres now (carried: each period evaluates the motion once)
    centres_next: jax.Array  # [M, 2] ... at the end of this period (carried, so the step reads it)
    obs_dist: jax.Array  # [N + 1, M] attacker (row 0) and defenders to each obstacle boundary now
    obs_unit: jax.Array  # [N + 1, M, 2] unit vectors from each obstacle centre to each agent now
    alive: jax.Array  # bool
    outcome: jax.Array  # int32, RUNNING until the episode ends
    capture_time: jax.Array  # time the escort stage began (inf before)
    event_time: jax.Array  # time the episode ended, within its last period (inf while running)
    min_J: jax.Array  # min over escort steps and defenders of the reported J (alpha_V)
    min_J_hat: jax.Array  # ... and of J-hat (alpha_hat)
    breaches: jax.Array  # int32, escort steps with the attacker leaving the reported set
    min_clearance: jax.Array  # min agent-to-obstacle boundary distance, swept over each period
    min_gap: jax.Array  # min attacker-defender centre distance, swept over each period
    peak_speed: jax.Array  # max defender speed
    contact_speed_A: jax.Array  # at the contact that ended the episode (0 if none): the attacker's ...
    contact_speed_D: jax.Array  # ... and that defender's velocity component toward the other [m/s]
    mism: object = None  # jaxherd.mismatch.Mismatch where Config switches a mismatch on, else None
    latent: object = None  # [Config.latent_draws] float32 uniforms of the segment draws where > 0, else None
    latent_at: object = None  # [ceil(latent_draws / 3)] int32: the period segment k was drawn (-1: not yet)


class Summary(NamedTuple):
    """One episode, reduced: what a sweep table row holds."""

    outcome: jax.Array  # int32 index into OUTCOMES
    steps: jax.Array  # int32 control periods simulated
    capture_time: jax.Array  # [s]; NaN-free: inf if never captured
    escort_time: jax.Array  # [s]; 0 if the escort never started
    min_J: jax.Array
    min_J_hat: jax.Array
    breaches: jax.Array
    pc_events: jax.Array
    event_time: jax.Array  # [s] when the episode ended, within its last period
    min_clearance: jax.Array  # [m] swept: the minimum over continuous time
    min_gap: jax.Array  # [m] smallest attacker-defender distance, swept
    peak_speed: jax.Array
    strategy: jax.Array  # int32 index into STRATEGIES
    escape_range: jax.Array  # the attacker's R_e
    speed_fraction: jax.Array  # the attacker's speed as a fraction of V_A
    contact_speed_A: jax.Array  # [m/s] at the contact that ended the episode (0 if none): the attacker's
    contact_speed_D: jax.Array  # ... and the defender's velocity component along the line toward the other
