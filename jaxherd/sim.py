"""The world: initial state, the step function and the episode summary, pure functions of
(key, state, static config, traced params).

Each period the world builds the controller's observation (:func:`observe`), calls its
``act`` (:mod:`jaxherd.controllers`: ``Config.controller`` names it), moves the attacker
by its strategy and every agent by its velocity, and judges the period in continuous
time from the physics and what the controller's report declares (:func:`_reported`).
The rollouts that scan the step are :mod:`jaxherd.batch` (and, for the worst-case
search, :mod:`jaxherd.adversary.rollout`)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxherd import attackers, controllers, events, geometry, mismatch, numerics, world
from jaxherd.controllers import Observation, Report
from jaxherd.types import (
    BREACH,
    CAPTURE,
    COLLISION,
    CONTACT,
    ESCORT,
    INTRUSION,
    NUMERICAL_FAULT,
    RUNNING,
    SUCCESS,
    TIMEOUT,
    Config,
    Obstacles,
    Params,
    State,
    Summary,
)


class Frame(NamedTuple):
    """One recorded control period (:func:`step_frame`): positions before the move."""

    t: jax.Array
    x_A: jax.Array  # [2]
    x_D: jax.Array  # [N, 2]
    u_D: jax.Array  # [N, 2] defender velocities applied this period
    stage: jax.Array  # int32, CAPTURE or ESCORT this period
    slot: jax.Array  # [N] int32, the reported guards (the fence edge defender i guards)
    centres: jax.Array  # [M, 2]
    alive: jax.Array
    report: Report  # what the controller declared this period
    ctrl: object  # the controller's state at the period start
    x_A_measured: jax.Array | None = None  # [2] the attacker as measured (Config.noise), else None
    x_D_measured: jax.Array | None = None  # [N, 2] the defenders as measured, else None

    @property
    def c_F(self):
        """The reported set's centre (the dual-stage fence centre) ``[2]``."""
        return self.report.set_centre

    @property
    def J(self):
        """The reported judgment function of each defender on its edge ``[N]`` (alpha_V)."""
        return self.report.J

    @property
    def r_pc(self):
        """The dual-stage controller's pursuit-circle centre ``[2]``."""
        return self.ctrl.r_pc


def initial_state(x_A, x_D, obstacles: Obstacles, config: Config, params: Params,
                  traits: attackers.Traits | None = None, areas=None, key=None) -> State:
    """The state at t = 0: the world's, with the controller's from its ``init``.

    Args:
      x_A: attacker start ``[2]``; x_D: defender starts ``[N, 2]``.
      obstacles: the episode's :class:`Obstacles`.
      config, params: as for :func:`step`.
      traits: the episode's attacker (:func:`jaxherd.attackers.sample_traits`);
        None takes :func:`jaxherd.attackers.nominal_traits`.
      areas: ``(x_P [2], r_P, x_T [2], r_T)``; None takes ``params.x_P`` and
        ``params.x_T`` with the middle of the ``r_P`` and ``r_T`` ranges.
      key: the episode key (the controller's ``init`` draws from its own stream of
        it, :func:`jaxherd.controllers.controller_key`); None: ``jax.random.key(0)``.
    """
    n = config.N
    dtype = x_D.dtype
    if traits is None:
        traits = attackers.nominal_traits(params)
    if areas is None:
        half = jnp.asarray(0.5, dtype)
        areas = (params.x_P, numerics.from_range(half, params.r_P),
                 params.x_T, numerics.from_range(half, params.r_T))
    if key is None:
        key = jax.random.key(0)
    x_P, r_P, x_T, r_T = areas
    zero = jnp.zeros((), dtype)
    inf = jnp.asarray(jnp.inf, dtype)
    centres = world.obstacle_centres(obstacles, zero, config.obstacle_kinds)
    centres_next = world.obstacle_centres(obstacles, jnp.asarray(config.dt, dtype), config.obstacle_kinds)
    obs_dist, obs_unit = world.agent_geometry(x_A, x_D, centres, obstacles)
    state = State(
        step=jnp.zeros((), jnp.int32), x_A=x_A, x_D=x_D, ctrl=None,
        stage=jnp.asarray(CAPTURE, jnp.int32), pc_events=jnp.zeros((), jnp.int32),
        slot=jnp.full(n, -1, jnp.int32), esc_steps=jnp.zeros((), jnp.int32),
        att_count=jnp.zeros((), jnp.uint32), att_timer=zero,
        att_vertex=jnp.asarray(-1, jnp.int32), att_angle=zero,
        strategy=traits.strategy, escape_range=traits.escape_range,
        speed_fraction=traits.speed_fraction, headings=traits.headings,
        x_P=x_P, r_P=r_P, x_T=x_T, r_T=r_T,
        obstacles=obstacles, centres=centres, centres_next=centres_next,
        obs_dist=obs_dist, obs_unit=obs_unit,
        alive=jnp.asarray(True), outcome=jnp.asarray(RUNNING, jnp.int32),
        capture_time=inf, min_J=inf, min_J_hat=inf, breaches=jnp.zeros((), jnp.int32),
        event_time=inf, min_clearance=inf, min_gap=inf, peak_speed=zero,
        contact_speed_A=zero, contact_speed_D=zero, mism=mismatch.initial(config, x_A, x_D, key),
        latent=_hash_latent(key, config), latent_at=_no_draws(config),
    )
    controller = controllers.get(config.controller)
    ctrl = controller.init(controllers.controller_key(key, controller), observe(state, config),
                           controller_params(controller, params, dtype), controller.options(config))
    return state._replace(ctrl=ctrl)


def _hash_latent(key, config: Config):
    """``State.latent`` at reset: the hash's own segment draws of ``key``
    (:func:`jaxherd.attackers.draw_segment`), None where ``config.latent_draws`` is 0."""
    if not config.latent_draws:
        return None
    k0, k1 = _key_words(key)
    return numerics.hash_uniform(k0, k1, jnp.arange(config.latent_draws, dtype=jnp.uint32))


def _no_draws(config: Config):
    """``State.latent_at`` at reset: ``-1`` for each latent segment (none drawn yet), None where
    ``config.latent_draws`` is 0."""
    if not config.latent_draws:
        return None
    return jnp.full(-(-config.latent_draws // 3), -1, jnp.int32)


def _record_draw(latent_at, count, new_count, step):
    """``State.latent_at`` with segment ``count`` recorded as drawn at period ``step`` where the
    period drew it (``new_count > count``); None stays None."""
    if latent_at is None:
        return None
    drawn = (jnp.arange(latent_at.shape[0], dtype=jnp.uint32) == count) & (new_count > count)
    return jnp.where(drawn, step, latent_at)


def controller_params(controller, params: Params, dtype) -> Params:
    """The ``params`` a controller sees: ``ctrl`` holds its own parameters by their short
    names, those of ``params.ctrl`` (keyed ``<controller>.<name>``, as in a spec) and its
    defaults for the rest; other controllers' entries are left out."""
    prefix = controller.name + "."
    given = {k.removeprefix(prefix): v for k, v in params.ctrl.items() if k.startswith(prefix)}
    defaults = {k: jnp.asarray(v, dtype) for k, v in controller.params.items() if k not in given}
    return params._replace(ctrl={**defaults, **given})


def observe(state: State, config: Config) -> Observation:
    """What the controller would see at the start of the period with exact, immediate sensing."""
    return Observation(
        t=state.step.astype(state.x_D.dtype) * config.dt, x_A=state.x_A, x_D=state.x_D,
        obs_dist=state.obs_dist[1:], obs_unit=state.obs_unit[1:], centres=state.centres,
        radius=state.obstacles.radius, mask=state.obstacles.mask,
        x_P=state.x_P, r_P=state.r_P, x_T=state.x_T, r_T=state.r_T)


def sense(key, state: State, config: Config, params: Params):
    """The controller's :class:`Observation` under sensing noise and delay (``Config.observes``).

    The agent positions pass through :func:`jaxherd.mismatch.measure`; the
    defenders' obstacle geometry is that of the positions seen, against the
    obstacles now (their closed-form motion is known). The areas are exact.

    Returns:
      ``(observation, mism, measured)``: the observation, the new ``State.mism`` and the
      positions measured this period (:class:`jaxherd.mismatch.Seen`, before the delay).
    """
    exact = observe(state, config)
    measured, seen, mism = mismatch.measure(key, state.step, state.mism, mismatch.Seen(state.x_A, state.x_D),
                                            config, params)
    dist, unit = geometry.obstacle_distance(seen.x_D, state.centres, state.obstacles.radius,
                                            state.obstacles.mask)
    return exact._replace(x_A=seen.x_A, x_D=seen.x_D, obs_dist=dist, obs_unit=unit), mism, measured


def _key_words(key):
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    return key[0].astype(jnp.uint32), key[1].astype(jnp.uint32)


class Judged(NamedTuple):
    """What :func:`_judge` finds of one period besides its outcome."""

    finite: jax.Array  # bool: every new position is finite
    breached: jax.Array  # bool: the attacker left the fence before any earlier event
    clearance: jax.Array  # smallest agent-to-obstacle boundary distance until the period's end
    gap: jax.Array  # smallest attacker-defender distance until the period's end
    contact_speeds: jax.Array  # [2] attacker's and defender's speed toward each other at the first contact


EVENT_PRIORITY = (COLLISION, CONTACT, INTRUSION, BREACH, SUCCESS)
"""Events of a period, in the order that resolves an exact tie in time."""


def first_event(times, finite, step, horizon: int):
    """The period's outcome from its events' times.

    Args:
      times: the fractions of the period at which each event of :data:`EVENT_PRIORITY`
        first happens, in that order (``events.NEVER``: not in this period).
      finite: bool, every position of the period is finite.
      step, horizon: the period's number and the episode's periods (static): the last
        period without an event is a timeout.

    Returns:
      ``(outcome, s_end)``: the earliest event's code (an exact tie goes to the first of
      :data:`EVENT_PRIORITY`), else TIMEOUT or RUNNING, NUMERICAL_FAULT where not
      ``finite``; and the fraction of the period at which the episode ended (1 where
      no event happened or not ``finite``).
    """
    # Going from the last priority to the first, ``<=`` hands a tie to the first.
    first = jnp.asarray(events.NEVER, times[0].dtype)
    event_code = jnp.asarray(RUNNING, jnp.int32)
    for s_k, code in reversed(tuple(zip(times, EVENT_PRIORITY, strict=True))):
        earlier = s_k <= first
        first = jnp.where(earlier, s_k, first)
        event_code = jnp.where(earlier, code, event_code)
    happened = first <= 1.0
    timeout = step + 1 >= horizon
    outcome = jnp.where(happened, event_code, jnp.where(timeout, TIMEOUT, RUNNING))
    outcome = jnp.where(finite, outcome, NUMERICAL_FAULT).astype(jnp.int32)
    return outcome, jnp.where(finite & happened, first, 1.0)


def _judge(state: State, config: Config, p: Params, start, end, centres1, escorting, fence, velocities,
           success_always: bool = False):
    """The outcome of one period, judged in continuous time (:mod:`jaxherd.events`).

    Args:
      start, end: ``(x_A [2], x_D [N, 2])`` at the start and the end of the period.
      centres1: obstacle centres at the end ``[M, 2]`` (those at the start are ``state.centres``).
      escorting: bool, the period is in the escort stage (breach and arrival count).
      fence: the reported set ``(vertices at the start [K, 2], at the end [K, 2], outward
        normals [K, 2], its centre at the end [2])``, or None (static: no set, no breach).
      velocities: ``(u_A [2], u_D [N, 2])``, the velocities of the period.
      success_always: static; arrival counts outside the escort stage too (a
        controller that declares no phase).

    Returns:
      ``(outcome, s_end, judged)``: the outcome code (RUNNING if nothing
      happened), the fraction of the period at which the episode ended (1 for
      a timeout or a numerical fault) and a :class:`Judged`. The episode ends
      with the earliest event; an exact tie goes to the first of
      :data:`EVENT_PRIORITY`. A non-finite position is a numerical fault,
      whatever else happened.
    """
    (x_A, x_D), (x_A1, x_D1) = start, end
    n = config.N
    obs = state.obstacles
    finite = jnp.all(jnp.isfinite(x_A1)) & jnp.all(jnp.isfinite(x_D1))
    if fence is not None:
        finite = finite & jnp.all(jnp.isfinite(fence[3]))

    agents0 = jnp.concatenate([x_A[None], x_D], axis=0)  # [N + 1, 2]
    agents1 = jnp.concatenate([x_A1[None], x_D1], axis=0)
    # One obstacle slot at a time (M is static): elementwise over the agents, then a running
    # minimum, which XLA's CPU code runs several times faster than one reduction over [N + 1, M].
    rel = [(agents0 - state.centres[m], agents1 - centres1[m]) for m in range(obs.radius.shape[0])]
    s_obs = jnp.full(n + 1, events.NEVER, x_A.dtype)
    for m, (rel0, rel1) in enumerate(rel):
        entry = events.disc_entry(rel0, rel1, obs.radius[m] + p.agent_radius)
        s_obs = jnp.minimum(s_obs, jnp.where(obs.mask[m], entry, events.NEVER))
    gap0, gap1 = x_A - x_D, x_A1 - x_D1  # [N, 2]
    s_contact = events.disc_entry(gap0, gap1, p.agent_radius)
    s_intrusion = events.disc_entry(x_A - state.x_P, x_A1 - state.x_P, state.r_P)
    if fence is None:
        s_breach = jnp.asarray(events.NEVER, x_A.dtype)
    else:
        B0, B1, n_out, _ = fence
        inside0 = geometry.edge_inner_distances(x_A, B0, n_out)
        inside1 = geometry.edge_inner_distances(x_A1, B1, n_out)
        s_breach = jnp.where(escorting, events.polygon_exit(inside0, inside1), events.NEVER)
    s_arrival = events.disc_entry(x_A - state.x_T, x_A1 - state.x_T, state.r_T)
    s_success = s_arrival if success_always else jnp.where(escorting, s_arrival, events.NEVER)

    times = (jnp.min(s_obs), jnp.min(s_contact), s_intrusion, s_breach, s_success)
    outcome, s_end = first_event(times, finite, state.step, config.horizon)

    clearance = jnp.full(n + 1, geometry.FAR, x_A.dtype)
    for m, (rel0, rel1) in enumerate(rel):
        dist = events.min_distance(rel0, rel1, s_end) - obs.radius[m]
        clearance = jnp.minimum(clearance, jnp.where(obs.mask[m], dist, geometry.FAR))
    # Who closed the gap: both velocities along the line between the pair at its first contact.
    u_A, u_D = velocities
    j = jnp.argmin(s_contact)
    s_j = jnp.minimum(s_contact[j], 1.0)
    toward = numerics.unit_vector(gap0[j] + s_j * (gap1[j] - gap0[j]))  # from the defender to the attacker
    judged = Judged(
        finite=finite,
        breached=finite & (s_breach <= s_end),
        clearance=jnp.min(clearance),
        gap=jnp.min(events.min_distance(gap0, gap1, s_end)),
        contact_speeds=jnp.stack([-(toward @ u_A), toward @ u_D[j]]),
    )
    return outcome, s_end, judged


def surrounded(x_A, x_D):
    """Whether the defenders surround the attacker: it lies inside their convex hull, i.e. no
    gap between bearing-neighbouring defenders, seen from the attacker, reaches pi."""
    rel = x_D - x_A
    ang = jnp.sort(jnp.arctan2(rel[:, 1], rel[:, 0]))
    gaps = jnp.diff(jnp.concatenate([ang, ang[:1] + 2 * jnp.pi]))
    return jnp.max(gaps) < jnp.pi


def defender_ring(x_A, x_D):
    """The attackers' fence where a controller declares no set: the polygon whose vertex k is
    the midpoint of the (k-1)-th and k-th defender in bearing order around the attacker, so
    that edge k passes through (and is guarded by) the k-th.

    Returns:
      ``(vertices [N, 2], guards [N] int32)``.
    """
    rel = x_D - x_A
    order = jnp.argsort(jnp.arctan2(rel[:, 1], rel[:, 0]))
    ring = x_D[order]
    return 0.5 * (ring + jnp.roll(ring, 1, axis=0)), jnp.argsort(order).astype(jnp.int32)


def _reported(declares, report: Report, state: State, x_A, x_D, dt):
    """What the world reads of a report: the phase, the set and the attackers' fence and guards.

    Returns:
      ``(escorting, fence, beacons [N, 2], guards [N])``; ``fence`` (for :func:`_judge`) is
      None without a set. Without a phase the escort stage starts when the defenders first
      surround the attacker (:func:`surrounded`); without a set the attackers aim at the
      :func:`defender_ring`; with a set but no guards each defender guards the edge whose
      midpoint is nearest to it.
    """
    if "phase" in declares:
        escorting = report.escorting
    else:
        escorting = (state.stage == ESCORT) | surrounded(x_A, x_D)
    if "set" in declares:
        centre1 = report.set_centre + dt * report.set_velocity
        B = report.set_centre + report.set_offsets
        fence = (B, centre1 + report.set_offsets, report.set_normals, centre1)
        if "guards" in declares:
            slot = report.guards
        else:  # each defender guards the edge whose midpoint is nearest
            mid = 0.5 * (B + jnp.roll(B, -1, axis=0))
            slot = jnp.argmin(numerics.safe_norm(x_D[:, None] - mid[None]), axis=1).astype(jnp.int32)
    else:
        fence = None
        B, slot = defender_ring(x_A, x_D)
        if "guards" in declares:
            slot = report.guards
    return escorting, fence, B, slot


def step_frame(key, state: State, config: Config, params: Params, u_A=None, escort_only: bool = False,
               u_A_filter=None, attacker=None):
    """One control period: the controller acts on its observation, the world moves and
    judges; :func:`step`, which returns the new state, and the period's :class:`Frame`.

    ``u_A`` (``[2]``, optional) is the attacker's velocity this period, used
    instead of its strategy (:mod:`jaxherd.adversary`); None is the strategy.
    ``u_A_filter`` (optional, a function ``(u_A, x_A, x_D, u_D) -> u_A``)
    passes the attacker's velocity through a filter once the defenders'
    velocities of the period ``u_D`` are known (the no-contact filter of
    :mod:`jaxherd.adversary.safety`); None leaves it as it is. ``attacker``
    (optional, a function ``(x_A, x_D, report) -> u_A``) gives the attacker's
    velocity from what it sees once the controller has acted, instead of ``u_A``
    or its strategy: the positions and the period's report, whose ``guards`` are
    those the world hands attackers (:func:`_reported`; a closed-loop law of
    :mod:`jaxherd.adversary.laws`).

    ``escort_only`` (static) steps a state in the escort stage (or ended) with the
    controller's ``act_escort`` (the dual-stage controller without the capture stage's
    work: about half the cost, equal to the whole step up to rounding in the last bits,
    as XLA fuses the two programs differently). :func:`jaxherd.batch.run_batch` steps an
    episode so from the period after its capture stage ended.
    """
    p = params
    dt = config.dt
    dtype = state.x_D.dtype
    k0, k1 = _key_words(key)
    t = state.step.astype(dtype) * dt
    x_A, x_D = state.x_A, state.x_D
    obs = state.obstacles

    controller = controllers.get(config.controller)
    act = controller.act_escort if escort_only else controller.act
    if act is None:
        raise ValueError(f"controller {controller.name!r} has no act_escort (escort_only)")
    mism, measured = state.mism, None
    if config.observes:
        seen, mism, measured = sense(key, state, config, p)
    else:
        seen = observe(state, config)
    u_D, ctrl, report = act(controllers.controller_key(key, controller), seen, state.ctrl,
                            controller_params(controller, p, dtype), controller.options(config))
    if config.inertia != "none":  # the velocity flown, held over the period (jaxherd.mismatch.fly)
        u_D = mismatch.fly(config.inertia, mism.v_D, u_D, p, dt)
        mism = mism._replace(v_D=u_D)
    escorting, fence, B, slot = _reported(controller.declares, report, state, x_A, x_D, dt)
    stage = jnp.where(escorting, ESCORT, CAPTURE).astype(jnp.int32)

    # Attacker: a new heading segment whenever the current one has run out.
    att_timer, att_count, att_vertex, att_angle = attackers.advance_segment(
        k0, k1, escorting, state.att_timer, state.att_count, state.att_vertex, state.att_angle,
        dt, p, config.N, state.latent)
    traits = attackers.Traits(state.strategy, state.escape_range, state.speed_fraction, state.headings)
    if attacker is not None:
        u_A = attacker(x_A, x_D, report._replace(guards=slot))
    if u_A is None:
        u_A = attackers.attacker_velocity(x_A, x_D, slot, escorting, B, att_vertex, att_angle, att_count,
                                          traits, state.x_P, state.obs_dist[0], state.obs_unit[0], p,
                                          config.strategies)
    if u_A_filter is not None:
        u_A = u_A_filter(u_A, x_A, x_D, u_D)

    # Integrate (single integrators), then judge the period in continuous time.
    x_A1 = x_A + dt * u_A
    x_D1 = x_D + dt * u_D
    # The end-of-period centres were evaluated last period: carried, they are computed once, where
    # XLA would otherwise recompute every slot's closed form inside each test that reads one slot.
    centres1 = state.centres_next
    centres2 = world.obstacle_centres(obs, (state.step + 2).astype(dtype) * dt, config.obstacle_kinds)
    obs_dist, obs_unit = world.agent_geometry(x_A1, x_D1, centres1, obs)
    outcome, s_end, judged = _judge(state, config, p, (x_A, x_D), (x_A1, x_D1), centres1, escorting, fence,
                                    (u_A, u_D), success_always="phase" not in controller.declares)

    def running_min(old, value):  # over the escort stage; no diagnostic: NaN (not applicable)
        if value is None:
            return jnp.full_like(old, jnp.nan)
        return jnp.where(escorting, jnp.minimum(old, jnp.min(value)), old)

    events_now = jnp.zeros((), jnp.int32) if report.events is None else report.events
    speeds = numerics.safe_norm(u_D)
    new = State(
        step=state.step + 1, x_A=x_A1, x_D=x_D1, ctrl=ctrl, stage=stage,
        pc_events=state.pc_events + events_now, slot=slot,
        esc_steps=state.esc_steps + escorting.astype(jnp.int32),
        att_count=att_count, att_timer=att_timer, att_vertex=att_vertex, att_angle=att_angle,
        strategy=state.strategy, escape_range=state.escape_range,
        speed_fraction=state.speed_fraction, headings=state.headings,
        x_P=state.x_P, r_P=state.r_P, x_T=state.x_T, r_T=state.r_T,
        obstacles=obs, centres=centres1, centres_next=centres2, obs_dist=obs_dist, obs_unit=obs_unit,
        alive=outcome == RUNNING, outcome=outcome,
        capture_time=jnp.where(escorting & (state.stage == CAPTURE), t, state.capture_time),
        event_time=jnp.where(outcome == RUNNING, state.event_time, t + s_end * dt),
        min_J=running_min(state.min_J, report.J),
        min_J_hat=running_min(state.min_J_hat, report.J_hat),
        breaches=state.breaches + judged.breached.astype(jnp.int32),
        min_clearance=jnp.where(judged.finite, jnp.minimum(state.min_clearance, judged.clearance),
                                state.min_clearance),
        min_gap=jnp.where(judged.finite, jnp.minimum(state.min_gap, judged.gap), state.min_gap),
        peak_speed=jnp.maximum(state.peak_speed, jnp.max(speeds)),
        contact_speed_A=jnp.where(outcome == CONTACT, judged.contact_speeds[0], state.contact_speed_A),
        contact_speed_D=jnp.where(outcome == CONTACT, judged.contact_speeds[1], state.contact_speed_D),
        mism=mism, latent=state.latent,
        latent_at=_record_draw(state.latent_at, state.att_count, att_count, state.step),
    )
    # A finished episode is frozen: every leaf keeps its final value.
    new = jax.tree.map(lambda a, b: jnp.where(state.alive, a, b), new, state)
    frame = Frame(t, x_A, x_D, u_D, stage, slot, state.centres, state.alive, report, state.ctrl,
                  *((measured.x_A, measured.x_D) if config.noise else (None, None)))
    return new, frame


def step(key, state: State, config: Config, params: Params, u_A=None, escort_only: bool = False) -> State:
    """Advance one episode by one control period.

    Args:
      key: the episode's PRNG key (constant over the episode: the attacker's
        random choices are counter-based draws from it; the controller draws
        from its own stream of it).
      state: the current :class:`State`.
      config: static :class:`Config`.
      params: traced :class:`Params`.
      u_A: the attacker's velocity this period ``[2]`` instead of its
        strategy's (:mod:`jaxherd.adversary`); None: the strategy.
      escort_only: static; see :func:`step_frame`.

    Returns:
      The next state; a finished episode (``alive`` False) is returned unchanged.
    """
    return step_frame(key, state, config, params, u_A, escort_only)[0]


def summarize(state: State, config: Config) -> Summary:
    """Reduce a final state to its :class:`Summary`."""
    return Summary(
        outcome=state.outcome, steps=state.step, capture_time=state.capture_time,
        escort_time=state.esc_steps.astype(state.x_A.dtype) * config.dt,
        min_J=state.min_J, min_J_hat=state.min_J_hat, breaches=state.breaches,
        pc_events=state.pc_events, event_time=state.event_time,
        min_clearance=state.min_clearance, min_gap=state.min_gap,
        peak_speed=state.peak_speed, strategy=state.strategy, escape_range=state.escape_range,
        speed_fraction=state.speed_fraction,
        contact_speed_A=state.contact_speed_A, contact_speed_D=state.contact_speed_D,
    )
