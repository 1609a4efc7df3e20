"""The layout experiment of issue 26: the escort-only period's heaviest parts on
coordinate-major arrays, against today's ``[..., 2]`` layout (paper scenario, N = 3, M = 8).

    python benchmarks/layout.py parts --lane-minor  # each part of the escort-only period alone
    python benchmarks/layout.py marginal --reps 4   # what each part costs inside the block
    python benchmarks/layout.py compare --reps 8    # today's block against the xy block, alternated
    python benchmarks/layout.py check               # the two agree on the same states

Every timing is one 64-lane block (``batch.CPU_LANES``) of escort-stage states, vmapped per
episode as :func:`jaxherd.batch.run_batch` steps them, on one device, in process CPU time
(every thread of the process), so a shared machine's other jobs count less than in wall time.
The states are 64 paper episodes after 300 periods of the whole step (all in the escort stage
or ended).

``parts`` times each part of :func:`jaxherd.sim.step_frame` with ``escort_only=True`` alone,
vmapped over the lanes in a loop of :data:`jaxherd.batch.BLOCK` periods, on that period's
inputs: the controller (``act_escort``), the attacker (segment and velocity), the obstacle
motion, the agent-obstacle geometry and the judge (:func:`jaxherd.sim._judge`), beside the
whole escort-only step. ``--lane-minor`` adds the agent-obstacle geometry and the obstacle
tests alone three ways: today's, coordinate-major (vmapped) and coordinate-major written
without ``vmap`` on ``[N + 1, M, lanes]`` arrays (lane axis minor).

``marginal`` times today's block against the block with one part (:data:`KNOCKOUTS`) replaced
by a constant of its shape, alternated, ``--reps`` pairs each (``--only WORD ...``: the parts
whose name holds a word): the time saved is what the part costs inside the compiled block.

``compare`` times today's escort-only block against the same block with the agent-obstacle
geometry and the judge's swept tests written on coordinate-major arrays (x and y apart:
:func:`geometry_xy`, :func:`judge_xy`; still per-episode functions, vmapped), the two compiled
programs run in turn ``--reps`` times, and prints each pair's ratio.

``--variant xy_judge`` sets against today's the block with the whole judge coordinate-major
as well (:func:`_judge_all_xy`: every test, the contact speeds by a one-hot sum).

``check`` runs both blocks from the same states and prints the largest differences of every
floating state field (float32 rounding, amplified over the block's periods) and whether the
discrete fields (outcome, alive, stage, counters) are equal; and one period of the two
geometries and judges on the same inputs.
"""

from __future__ import annotations

import argparse
import contextlib
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from jaxherd import attackers, batch, controllers, escort, events, geometry, numerics, scenarios, sim, world
from jaxherd.types import CONTACT, RUNNING, Config, make_params

LANES = batch.CPU_LANES
PERIODS = batch.BLOCK


def escort_states(config: Config, params, lanes: int = LANES, warm: int = 300):
    """Keys and states of ``lanes`` paper episodes after ``warm`` periods of the whole step."""
    keys = batch.episode_keys(0, 0, np.arange(lanes))
    s = jax.vmap(lambda k: scenarios.paper_state(k, config, params))(keys)
    vfull = jax.vmap(lambda k, s: sim.step(k, s, config, params))
    s = jax.jit(lambda s: jax.lax.fori_loop(0, warm, lambda _, s: vfull(keys, s), s))(s)
    return keys, jax.block_until_ready(s)


def cpu_seconds(fn, *args, reps: int = 5):
    """Least process CPU seconds of ``reps`` calls of a compiled ``fn`` (after one warm-up)."""
    jax.block_until_ready(fn(*args))
    best = np.inf
    for _ in range(reps):
        t0 = time.process_time()
        jax.block_until_ready(fn(*args))
        best = min(best, time.process_time() - t0)
    return best


# --- the coordinate-major parts -----------------------------------------------------------------

def _dot(ax, ay, bx, by):
    return ax * bx + ay * by


def disc_entry_xy(d0x, d0y, d1x, d1y, radius):
    """:func:`jaxherd.events.disc_entry` on the coordinates apart (the same arithmetic)."""
    wx, wy = d1x - d0x, d1y - d0y
    a = _dot(wx, wy, wx, wy)
    b = _dot(d0x, d0y, wx, wy)
    c = _dot(d0x, d0y, d0x, d0y) - radius**2
    disc = b * b - a * c
    root = numerics.safe_div(c, -b + numerics.safe_sqrt(disc), fallback=events.NEVER)
    end_inside = _dot(d1x, d1y, d1x, d1y) < radius**2
    crossing = (b < 0) & (disc > 0) & (root <= 1.0)
    s = jnp.where(end_inside, jnp.minimum(root, 1.0), jnp.where(crossing, root, events.NEVER))
    return jnp.where(c < 0, 0.0, s)


def min_distance_xy(d0x, d0y, d1x, d1y, s_end):
    """:func:`jaxherd.events.min_distance` on the coordinates apart."""
    wx, wy = d1x - d0x, d1y - d0y
    s = jnp.clip(numerics.safe_div(-_dot(d0x, d0y, wx, wy), _dot(wx, wy, wx, wy), fallback=0.0), 0.0, s_end)
    dx, dy = d0x + s * wx, d0y + s * wy
    return numerics.safe_sqrt(_dot(dx, dy, dx, dy))


def geometry_xy(ax, ay, cx, cy, radius, mask):
    """:func:`jaxherd.world.agent_geometry` with agents ``ax, ay [A, 1]`` and centres
    ``cx, cy [1, M]`` apart (A = N + 1; a trailing lane axis broadcasts): ``dist [A, M]``,
    ``ux, uy [A, M]``."""
    dx, dy = ax - cx, ay - cy
    sq = dx * dx + dy * dy
    positive = sq > numerics.TINY
    norm = jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)
    inv = numerics.safe_div(1.0, norm)
    return jnp.where(mask, norm - radius, geometry.FAR), dx * inv, dy * inv


def judge_xy(a0, a1, c0, c1, radius, mask, agent_radius):
    """The obstacle part of :func:`jaxherd.sim._judge` on coordinates apart: every agent's
    first obstacle entry ``s_obs [A]`` and, given the period's end fraction, the clearance.

    Args:
      a0, a1: agents ``(x [A, 1], y [A, 1])`` at the start and end of the period.
      c0, c1: centres ``(x [1, M], y [1, M])`` at the start and end.

    Returns:
      ``(s_obs [A], clearance(s_end) -> [])``.
    """
    r0x, r0y, r1x, r1y = a0[0] - c0[0], a0[1] - c0[1], a1[0] - c1[0], a1[1] - c1[1]
    entry = disc_entry_xy(r0x, r0y, r1x, r1y, radius + agent_radius)
    s_obs = jnp.min(jnp.where(mask, entry, events.NEVER), axis=1)

    def clearance(s_end):
        dist = min_distance_xy(r0x, r0y, r1x, r1y, s_end) - radius
        return jnp.min(jnp.where(mask, dist, geometry.FAR), axis=(0, 1))
    return s_obs, clearance


# --- the step with the xy parts -----------------------------------------------------------------

@contextlib.contextmanager
def xy_parts():
    """Trace the step with :func:`geometry_xy` as ``world.agent_geometry`` and
    :func:`judge_xy` as the obstacle tests of ``sim._judge`` (a benchmark-only patch; the
    library is untouched)."""

    def agent_geometry(x_A, x_D, centres, obs):
        agents = jnp.concatenate([x_A[None], x_D], axis=0)
        dist, ux, uy = geometry_xy(agents[:, :1], agents[:, 1:], centres[None, :, 0], centres[None, :, 1],
                                   obs.radius, obs.mask)
        return dist, jnp.stack([ux, uy], axis=-1)

    with patched((world, "agent_geometry", agent_geometry), (sim, "_judge", partial(_judge_with, judge_xy))):
        yield


@contextlib.contextmanager
def patched(*replacements):
    """Module attributes ``(module, name, value)`` replaced while tracing (a benchmark-only patch)."""
    saved = [(module, name, getattr(module, name)) for module, name, _ in replacements]
    for module, name, value in replacements:
        setattr(module, name, value)
    try:
        yield
    finally:
        for module, name, value in saved:
            setattr(module, name, value)


def obstacle_tests_today(a0, a1, c0, c1, radius, mask, agent_radius):
    """The obstacle tests of ``sim._judge`` as they are, in :func:`judge_xy`'s signature."""
    agents0, agents1 = (jnp.concatenate(a, axis=-1) for a in (a0, a1))
    centres0, centres1 = (jnp.concatenate(c, axis=0).T for c in (c0, c1))
    rel = [(agents0 - centres0[m], agents1 - centres1[m]) for m in range(radius.shape[0])]
    s_obs = jnp.full(agents0.shape[0], events.NEVER, agents0.dtype)
    for m, (rel0, rel1) in enumerate(rel):
        entry = events.disc_entry(rel0, rel1, radius[m] + agent_radius)
        s_obs = jnp.minimum(s_obs, jnp.where(mask[m], entry, events.NEVER))

    def clearance(s_end):
        out = jnp.full(agents0.shape[0], geometry.FAR, agents0.dtype)
        for m, (rel0, rel1) in enumerate(rel):
            dist = events.min_distance(rel0, rel1, s_end) - radius[m]
            out = jnp.minimum(out, jnp.where(mask[m], dist, geometry.FAR))
        return jnp.min(out)
    return s_obs, clearance


def _judge_with(obstacle_tests, state, config, p, start, end, centres1, escorting, fence, velocities,
                success_always=False, drop=()):
    """``sim._judge`` with its obstacle tests from ``obstacle_tests`` (:func:`judge_xy`'s
    signature; the rest as it is), less the parts named in ``drop`` (constants in their
    place): ``contact_speeds``, ``gap``, ``breach``, ``areas`` (intrusion and arrival)."""
    (x_A, x_D), (x_A1, x_D1) = start, end
    obs = state.obstacles
    finite = jnp.all(jnp.isfinite(x_A1)) & jnp.all(jnp.isfinite(x_D1))
    if fence is not None:
        finite = finite & jnp.all(jnp.isfinite(fence[3]))
    agents0 = jnp.concatenate([x_A[None], x_D], axis=0)
    agents1 = jnp.concatenate([x_A1[None], x_D1], axis=0)
    s_obs, clearance_at = obstacle_tests((agents0[:, :1], agents0[:, 1:]), (agents1[:, :1], agents1[:, 1:]),
                                   (state.centres[None, :, 0], state.centres[None, :, 1]),
                                   (centres1[None, :, 0], centres1[None, :, 1]),
                                   obs.radius, obs.mask, p.agent_radius)
    gap0, gap1 = x_A - x_D, x_A1 - x_D1
    s_contact = events.disc_entry(gap0, gap1, p.agent_radius)
    s_intrusion = events.disc_entry(x_A - state.x_P, x_A1 - state.x_P, state.r_P)
    if fence is None or "breach" in drop:
        s_breach = jnp.asarray(events.NEVER, x_A.dtype)
    else:
        B0, B1, n_out, _ = fence
        inside0 = geometry.edge_inner_distances(x_A, B0, n_out)
        inside1 = geometry.edge_inner_distances(x_A1, B1, n_out)
        s_breach = jnp.where(escorting, events.polygon_exit(inside0, inside1), events.NEVER)
    s_arrival = events.disc_entry(x_A - state.x_T, x_A1 - state.x_T, state.r_T)
    s_success = s_arrival if success_always else jnp.where(escorting, s_arrival, events.NEVER)
    if "areas" in drop:
        s_intrusion = s_success = jnp.asarray(events.NEVER, x_A.dtype)
    times = (jnp.min(s_obs), jnp.min(s_contact), s_intrusion, s_breach, s_success)
    outcome, s_end = sim.first_event(times, finite, state.step, config.horizon)
    u_A, u_D = velocities
    j = jnp.argmin(s_contact)
    s_j = jnp.minimum(s_contact[j], 1.0)
    toward = numerics.unit_vector(gap0[j] + s_j * (gap1[j] - gap0[j]))
    speeds = jnp.stack([-(toward @ u_A), toward @ u_D[j]])
    gap = jnp.min(events.min_distance(gap0, gap1, s_end))
    judged = sim.Judged(
        finite=finite, breached=finite & (s_breach <= s_end), clearance=clearance_at(s_end),
        gap=jnp.zeros_like(gap) if "gap" in drop else gap,
        contact_speeds=jnp.zeros_like(speeds) if "contact_speeds" in drop else speeds)
    return outcome, s_end, judged


def _judge_all_xy(state, config, p, start, end, centres1, escorting, fence, velocities, success_always=False):
    """``sim._judge`` with x and y apart throughout: every test on coordinate arrays, the
    contact speeds picked by a one-hot sum instead of a gather."""
    (x_A, x_D), (x_A1, x_D1) = start, end
    obs = state.obstacles
    ax0, ay0, ax1, ay1 = x_A[0], x_A[1], x_A1[0], x_A1[1]
    dx0, dy0, dx1, dy1 = x_D[:, 0], x_D[:, 1], x_D1[:, 0], x_D1[:, 1]
    finite = (jnp.isfinite(ax1) & jnp.isfinite(ay1) & jnp.all(jnp.isfinite(dx1))
              & jnp.all(jnp.isfinite(dy1)))
    if fence is not None:
        finite = finite & jnp.all(jnp.isfinite(fence[3]))

    def agents(ax, ay, dx, dy):
        return jnp.concatenate([ax[None], dx])[:, None], jnp.concatenate([ay[None], dy])[:, None]
    s_obs, clearance_at = judge_xy(agents(ax0, ay0, dx0, dy0), agents(ax1, ay1, dx1, dy1),
                                   (state.centres[None, :, 0], state.centres[None, :, 1]),
                                   (centres1[None, :, 0], centres1[None, :, 1]),
                                   obs.radius, obs.mask, p.agent_radius)
    g0x, g0y, g1x, g1y = ax0 - dx0, ay0 - dy0, ax1 - dx1, ay1 - dy1
    s_contact = disc_entry_xy(g0x, g0y, g1x, g1y, p.agent_radius)

    def area_entry(centre, radius):
        return disc_entry_xy(ax0 - centre[0], ay0 - centre[1], ax1 - centre[0], ay1 - centre[1], radius)
    s_intrusion = area_entry(state.x_P, state.r_P)
    if fence is None:
        s_breach = jnp.asarray(events.NEVER, x_A.dtype)
    else:
        B0, B1, n_out, _ = fence
        inside0 = -((ax0 - B0[:, 0]) * n_out[:, 0] + (ay0 - B0[:, 1]) * n_out[:, 1])
        inside1 = -((ax1 - B1[:, 0]) * n_out[:, 0] + (ay1 - B1[:, 1]) * n_out[:, 1])
        s_breach = jnp.where(escorting, events.polygon_exit(inside0, inside1), events.NEVER)
    s_arrival = area_entry(state.x_T, state.r_T)
    s_success = s_arrival if success_always else jnp.where(escorting, s_arrival, events.NEVER)
    times = (jnp.min(s_obs), jnp.min(s_contact), s_intrusion, s_breach, s_success)
    outcome, s_end = sim.first_event(times, finite, state.step, config.horizon)
    u_A, u_D = velocities
    onehot = jnp.arange(x_D.shape[0]) == jnp.argmin(s_contact)

    def pick(v):
        return jnp.sum(jnp.where(onehot, v, 0.0))
    s_j = jnp.minimum(pick(s_contact), 1.0)
    tx, ty = pick(g0x) + s_j * (pick(g1x) - pick(g0x)), pick(g0y) + s_j * (pick(g1y) - pick(g0y))
    sq = tx * tx + ty * ty
    positive = sq > numerics.TINY
    root = jnp.sqrt(jnp.where(positive, sq, 1.0))
    ux, uy = jnp.where(positive, tx / root, 0.0), jnp.where(positive, ty / root, 0.0)
    judged = sim.Judged(
        finite=finite, breached=finite & (s_breach <= s_end), clearance=clearance_at(s_end),
        gap=jnp.min(min_distance_xy(g0x, g0y, g1x, g1y, s_end)),
        contact_speeds=jnp.stack([-(ux * u_A[0] + uy * u_A[1]), ux * pick(u_D[:, 0]) + uy * pick(u_D[:, 1])]))
    return outcome, s_end, judged


@contextlib.contextmanager
def xy_judge():
    """:func:`xy_parts` with the whole judge coordinate-major (:func:`_judge_all_xy`)."""
    with xy_parts(), patched((sim, "_judge", _judge_all_xy)):
        yield


def escort_block(config: Config, params, keys):
    """One jitted block of :data:`PERIODS` escort-only periods over the lanes."""
    vesc = jax.vmap(lambda k, s: sim.step(k, s, config, params, escort_only=True))
    return jax.jit(lambda s: jax.lax.fori_loop(0, PERIODS, lambda _, s: vesc(keys, s), s))


def compiled_block(config, params, keys, states, variant: str):
    """:func:`escort_block` traced as :data:`VARIANTS` ``variant`` has it and compiled on ``states``."""
    block = escort_block(config, params, keys)
    with VARIANTS[variant]():
        return block.lower(states).compile()


VARIANTS = {"today": contextlib.nullcontext, "xy": xy_parts, "xy_judge": xy_judge}
"""The escort-only blocks compared: today's; the agent-obstacle geometry and the judge's
obstacle tests coordinate-major; and those with the whole judge coordinate-major."""


# --- what each part costs inside the compiled block: knocked out ------------------------------

def _no_obstacle_tests(a0, a1, c0, c1, radius, mask, agent_radius):
    never = jnp.full(a0[0].shape[0], events.NEVER, a0[0].dtype)
    return never, lambda s_end: jnp.asarray(geometry.FAR, s_end.dtype)


def _no_geometry(x_A, x_D, centres, obs):
    shape = (x_D.shape[0] + 1, centres.shape[0])
    return jnp.full(shape, geometry.FAR, x_D.dtype), jnp.zeros(shape + (2,), x_D.dtype)


def _no_judge(state, config, p, start, end, centres1, escorting, fence, velocities, success_always=False):
    far = jnp.asarray(geometry.FAR, state.x_A.dtype)
    return (jnp.asarray(RUNNING, jnp.int32), jnp.ones((), state.x_A.dtype),
            sim.Judged(jnp.asarray(True), jnp.asarray(False), far, far, jnp.zeros(2, state.x_A.dtype)))


def _no_game_layer(config, ev, x_A, xA_prev, t_edge, n_edge, v_Fc, tau, ellD_prev, g_prev, f_prev, *args):
    return 0.1 * t_edge, ellD_prev, g_prev, f_prev


def _judge_less(*drop):
    return ((sim, "_judge", partial(_judge_with, obstacle_tests_today, drop=drop)),)


KNOCKOUTS = {
    "nothing (the judge rewritten as benchmarks/layout.py has it)": _judge_less(),
    "obstacle tests (judge)": ((sim, "_judge", partial(_judge_with, _no_obstacle_tests)),),
    "obstacle tests as xy": ((sim, "_judge", partial(_judge_with, judge_xy)),),
    "contact speeds (judge)": _judge_less("contact_speeds"),
    "closest gap (judge)": _judge_less("gap"),
    "breach test (judge)": _judge_less("breach"),
    "intrusion and arrival tests (judge)": _judge_less("areas"),
    "the whole judge": ((sim, "_judge", _no_judge),),
    "agent-obstacle geometry": ((world, "agent_geometry", _no_geometry),),
    "obstacle motion": ((world, "obstacle_centres", lambda obs, t, kinds=None: obs.c0),),
    "attacker velocity": ((attackers, "attacker_velocity", lambda x_A, *a, **k: 0.1 * jnp.ones_like(x_A)),),
    "game layer": ((escort, "game_layer", _no_game_layer),),
    "plan layer": ((escort, "plan_layer", lambda config, x_D, *a: jnp.zeros(2, x_D.dtype)),),
}
"""Parts of the escort-only step replaced by a constant of their shape (or, ``as xy``, by the
coordinate-major version), one at a time: the block's time saved is what the part costs
inside the compiled block, fused with the rest (an upper bound on what a faster form of
that part can save)."""


# --- the per-part profile -----------------------------------------------------------------------

def period_inputs(key, state, config: Config, p):
    """The inputs of each part of one escort-only period of one episode (as step_frame computes them)."""
    dtype = state.x_D.dtype
    dt = config.dt
    k0, k1 = sim._key_words(key)
    controller = controllers.get(config.controller)
    seen = sim.observe(state, config)
    cp = sim.controller_params(controller, p, dtype)
    u_D, _, report = controller.act_escort(controllers.controller_key(key, controller), seen, state.ctrl, cp,
                                           controller.options(config))
    escorting, fence, B, slot = sim._reported(controller.declares, report, state, state.x_A, state.x_D, dt)
    seg = attackers.advance_segment(k0, k1, escorting, state.att_timer, state.att_count, state.att_vertex,
                                    state.att_angle, dt, p, config.N)
    traits = attackers.Traits(state.strategy, state.escape_range, state.speed_fraction, state.headings)
    u_A = attackers.attacker_velocity(state.x_A, state.x_D, slot, escorting, B, seg[2], seg[3], seg[1],
                                      traits, state.x_P, state.obs_dist[0], state.obs_unit[0], p,
                                      config.strategies)
    x_A1, x_D1 = state.x_A + dt * u_A, state.x_D + dt * u_D
    return dict(key=key, k0=k0, k1=k1, seen=seen, cp=cp, escorting=escorting, fence=fence, B=B, slot=slot,
                traits=traits, u_A=u_A, u_D=u_D, x_A1=x_A1, x_D1=x_D1)


def part_functions(config: Config, p):
    """name -> per-episode function of ``(state, inputs, bump)`` -> pytree, one part of the period."""
    controller = controllers.get(config.controller)
    dt = config.dt

    def moved(state, bump):
        return state._replace(x_A=state.x_A + bump)

    def ctrl(state, i, bump):
        s = moved(state, bump)
        seen = sim.observe(s, config)
        return controller.act_escort(controllers.controller_key(i["key"], controller), seen, s.ctrl, i["cp"],
                                     controller.options(config))[0]

    def attacker(state, i, bump):
        s = moved(state, bump)
        seg = attackers.advance_segment(i["k0"], i["k1"], i["escorting"], s.att_timer, s.att_count,
                                        s.att_vertex, s.att_angle, dt, p, config.N)
        return attackers.attacker_velocity(s.x_A, s.x_D, i["slot"], i["escorting"], i["B"], seg[2], seg[3],
                                           seg[1], i["traits"], s.x_P, s.obs_dist[0], s.obs_unit[0], p,
                                           config.strategies)

    def motion(state, i, bump):
        return world.obstacle_centres(state.obstacles, (state.step + 2).astype(bump.dtype) * dt + bump[0],
                                      config.obstacle_kinds)

    def geom(state, i, bump):
        return world.agent_geometry(i["x_A1"] + bump, i["x_D1"], state.centres_next, state.obstacles)

    def judge(state, i, bump):
        return sim._judge(state, config, p, (state.x_A, state.x_D), (i["x_A1"] + bump, i["x_D1"]),
                          state.centres_next, i["escorting"], i["fence"], (i["u_A"], i["u_D"]),
                          success_always="phase" not in controller.declares)

    def whole(state, i, bump):
        return sim.step(i["key"], moved(state, bump), config, p, escort_only=True)

    return dict(controller=ctrl, attacker=attacker, motion=motion, geometry=geom, judge=judge,
                whole_step=whole)


def timed_part(fn, states, inputs, reps: int):
    """ns per env-step of ``fn`` vmapped over the lanes, :data:`PERIODS` times in a loop
    (each iteration's input moved by a vanishing multiple of the last output, so XLA
    cannot hoist the part out of the loop)."""
    vfn = jax.vmap(fn)

    def loop(states, inputs):
        def body(_, bump):
            out = vfn(states, inputs, bump)
            total = sum(jnp.sum(leaf.astype(jnp.float32), axis=tuple(range(1, leaf.ndim)))
                        for leaf in jax.tree.leaves(out) if jnp.issubdtype(leaf.dtype, jnp.number))
            return bump + 1e-30 * total[:, None]
        return jax.lax.fori_loop(0, PERIODS, body, jnp.zeros((LANES, 2), jnp.float32))

    run = jax.jit(loop)
    return cpu_seconds(run, states, inputs, reps=reps) / (PERIODS * LANES) * 1e9


def parts_rows(config, p, keys, states, reps):
    inputs = jax.jit(jax.vmap(lambda k, s: period_inputs(k, s, config, p)))(keys, states)
    rows = []
    for name, fn in part_functions(config, p).items():
        rows.append((name, timed_part(fn, states, inputs, reps)))
        print(f"| {name} | {rows[-1][1]:.0f} |", flush=True)
    return rows, inputs


def lane_minor_parts(states, inputs, p, reps):
    """ns per env-step of the xy geometry and obstacle tests written without vmap on
    ``[A, M, lanes]`` arrays (lane axis minor), against the same vmapped per episode."""
    obs = states.obstacles
    agents1 = jnp.concatenate([inputs["x_A1"][:, None], inputs["x_D1"]], axis=1)  # [L, A, 2]
    agents0 = jnp.concatenate([states.x_A[:, None], states.x_D], axis=1)
    c0, c1 = states.centres, states.centres_next  # [L, M, 2]
    lm = dict(a0x=agents0[..., 0].T[:, None], a0y=agents0[..., 1].T[:, None],  # [A, 1, L]
              a1x=agents1[..., 0].T[:, None], a1y=agents1[..., 1].T[:, None],
              c0x=c0[..., 0].T[None], c0y=c0[..., 1].T[None], c1x=c1[..., 0].T[None], c1y=c1[..., 1].T[None],
              radius=obs.radius.T[None], mask=obs.mask.T[None])  # [1, M, L]
    ar = p.agent_radius

    def lane_minor(d, bump):
        a1x = d["a1x"] + bump
        dist, ux, uy = geometry_xy(a1x, d["a1y"], d["c1x"], d["c1y"], d["radius"], d["mask"])
        s_obs, _ = judge_xy((d["a0x"], d["a0y"]), (a1x, d["a1y"]), (d["c0x"], d["c0y"]),
                                (d["c1x"], d["c1y"]), d["radius"], d["mask"], ar)
        s_end = jnp.minimum(jnp.min(s_obs, axis=0), 1.0)
        r0x, r0y = d["a0x"] - d["c0x"], d["a0y"] - d["c0y"]
        r1x, r1y = a1x - d["c1x"], d["a1y"] - d["c1y"]
        dist2 = min_distance_xy(r0x, r0y, r1x, r1y, s_end) - d["radius"]
        clearance = jnp.min(jnp.where(d["mask"], dist2, geometry.FAR), axis=(0, 1))
        return jnp.sum(dist + ux + uy, axis=(0, 1)) + s_end + clearance  # [L]

    def per_episode(a0, a1, c0, c1, radius, mask, bump):
        a1 = a1.at[:, 0].add(bump)
        dist, ux, uy = geometry_xy(a1[:, :1], a1[:, 1:], c1[None, :, 0], c1[None, :, 1], radius, mask)
        s_obs, clear = judge_xy((a0[:, :1], a0[:, 1:]), (a1[:, :1], a1[:, 1:]),
                                (c0[None, :, 0], c0[None, :, 1]), (c1[None, :, 0], c1[None, :, 1]),
                                radius, mask, ar)
        s_end = jnp.minimum(jnp.min(s_obs), 1.0)
        return jnp.sum(dist + ux + uy) + s_end + clear(s_end)

    def today(a0, a1, c0, c1, radius, mask, bump):
        a1 = a1.at[:, 0].add(bump)
        dist, unit = geometry.obstacle_distance(a1, c1, radius, mask)
        s_obs = jnp.full(a0.shape[0], events.NEVER, a0.dtype)
        rel = [(a0 - c0[m], a1 - c1[m]) for m in range(c0.shape[0])]
        for m, (r0, r1) in enumerate(rel):
            entry = events.disc_entry(r0, r1, radius[m] + ar)
            s_obs = jnp.minimum(s_obs, jnp.where(mask[m], entry, events.NEVER))
        s_end = jnp.minimum(jnp.min(s_obs), 1.0)
        clearance = jnp.full(a0.shape[0], geometry.FAR, a0.dtype)
        for m, (r0, r1) in enumerate(rel):
            d = events.min_distance(r0, r1, s_end) - radius[m]
            clearance = jnp.minimum(clearance, jnp.where(mask[m], d, geometry.FAR))
        return jnp.sum(dist + unit[..., 0] + unit[..., 1]) + s_end + jnp.min(clearance)

    def looped(step):
        return jax.jit(lambda *a: jax.lax.fori_loop(0, PERIODS, lambda _, b: b + 1e-30 * step(*a, b),
                                                    jnp.zeros(LANES, jnp.float32)))

    args = (agents0, agents1, c0, c1, obs.radius, obs.mask)
    out = {}
    for name, fn in (("today, vmapped", today), ("xy, vmapped", per_episode)):
        out[name] = cpu_seconds(looped(jax.vmap(fn)), *args, reps=reps) / (PERIODS * LANES) * 1e9
    out["xy, lane minor (no vmap)"] = cpu_seconds(looped(lane_minor), lm, reps=reps) / (PERIODS * LANES) * 1e9
    return out


# --- commands -----------------------------------------------------------------------------------

def cmd_parts(args):
    config, p = Config(), make_params()
    keys, states = escort_states(config, p)
    print("| part of the escort-only period | CPU ns per env-step |\n|---|---|")
    _, inputs = parts_rows(config, p, keys, states, args.reps)
    if args.lane_minor:
        print("\n| geometry + obstacle tests | CPU ns per env-step |\n|---|---|")
        for name, ns in lane_minor_parts(states, inputs, p, args.reps).items():
            print(f"| {name} | {ns:.0f} |", flush=True)


def cmd_compare(args):
    config, p = Config(), make_params()
    keys, states = escort_states(config, p)
    other = args.variant
    blocks = {name: compiled_block(config, p, keys, states, name) for name in ("today", other)}
    per = PERIODS * LANES
    print(f"| pair | today [CPU ns/env-step] | {other} [CPU ns/env-step] | today / {other} |")
    print("|---|---|---|---|")
    ratios = []
    for r in range(args.reps):
        order = ("today", other) if r % 2 == 0 else (other, "today")
        ns = {name: cpu_seconds(blocks[name], states, reps=args.inner) / per * 1e9 for name in order}
        ratios.append(ns["today"] / ns[other])
        print(f"| {r + 1} | {ns['today']:.0f} | {ns[other]:.0f} | {ratios[-1]:.3f} |", flush=True)
    print(f"\nratio today / {other}: median {np.median(ratios):.3f}, min {min(ratios):.3f}, "
          f"max {max(ratios):.3f}")


def cmd_marginal(args):
    config, p = Config(), make_params()
    keys, states = escort_states(config, p)
    block = escort_block(config, p, keys)
    today = block.lower(states).compile()
    per = PERIODS * LANES
    print("| knocked out | today [CPU ns/env-step] | without it | saved | share of the block |")
    print("|---|---|---|---|---|")
    for name, replacements in KNOCKOUTS.items():
        if args.only and not any(word in name for word in args.only):
            continue
        with patched(*replacements):
            other = escort_block(config, p, keys).lower(states).compile()
        pairs = []
        for r in range(args.reps):
            order = (today, other) if r % 2 == 0 else (other, today)
            ns = [cpu_seconds(b, states, reps=args.inner) / per * 1e9 for b in order]
            pairs.append(ns if r % 2 == 0 else ns[::-1])
        a, b = np.median(np.asarray(pairs), axis=0)
        print(f"| {name} | {a:.0f} | {b:.0f} | {a - b:.0f} | {(a - b) / a:.0%} |", flush=True)


def cmd_check(args):
    config, p = Config(), make_params()
    keys, states = escort_states(config, p)
    out = {name: compiled_block(config, p, keys, states, name)(states) for name in ("today", args.variant)}
    a, b = (jax.tree_util.tree_flatten_with_path(out[k])[0] for k in ("today", args.variant))
    print("| state field | largest abs difference after one block | equal |\n|---|---|---|")
    for (path, x), (_, y) in zip(a, b, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        if x.dtype.kind == "f":
            fin = np.isfinite(x) & np.isfinite(y)
            same_inf = np.array_equal(np.isfinite(x), np.isfinite(y))
            diff = np.max(np.abs(x[fin] - y[fin]), initial=0.0)
            print(f"| {jax.tree_util.keystr(path)} | {diff:.3g} | {np.array_equal(x, y) and same_inf} |")
        else:
            print(f"| {jax.tree_util.keystr(path)} | - | {np.array_equal(x, y)} |")
    inputs = jax.jit(jax.vmap(lambda k, s: period_inputs(k, s, config, p)))(keys, states)
    def geo():
        return jax.jit(jax.vmap(lambda i, s: world.agent_geometry(i["x_A1"], i["x_D1"], s.centres_next,
                                                                  s.obstacles)))(inputs, states)
    today = geo()
    with xy_parts():
        xy = geo()
    print("\none period's geometry, largest abs difference: dist "
          f"{np.max(np.abs(today[0] - xy[0])):.3g}, unit {np.max(np.abs(today[1] - xy[1])):.3g}")

    def judged(i, s):
        return sim._judge(s, config, p, (s.x_A, s.x_D), (i["x_A1"], i["x_D1"]), s.centres_next,
                          i["escorting"], i["fence"], (i["u_A"], i["u_D"]))
    j_today = jax.jit(jax.vmap(judged))(inputs, states)
    judge = partial(_judge_with, judge_xy) if args.variant == "xy" else _judge_all_xy
    j_xy = jax.jit(jax.vmap(lambda i, s: judge(s, config, p, (s.x_A, s.x_D), (i["x_A1"], i["x_D1"]),
                                               s.centres_next, i["escorting"], i["fence"],
                                               (i["u_A"], i["u_D"]))))(inputs, states)
    print("one period's judge: outcomes equal "
          f"{np.array_equal(j_today[0], j_xy[0])}, s_end {np.max(np.abs(j_today[1] - j_xy[1])):.3g}, "
          f"clearance {np.max(np.abs(j_today[2].clearance - j_xy[2].clearance)):.3g}, contacts "
          f"{int(np.sum(np.asarray(j_today[0]) == CONTACT))}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=("parts", "compare", "marginal", "check"))
    ap.add_argument("--reps", type=int, default=5, help="timed calls (parts) or alternated pairs (compare)")
    ap.add_argument("--inner", type=int, default=3, help="calls per timing in compare (the least counts)")
    ap.add_argument("--variant", choices=tuple(VARIANTS)[1:], default="xy",
                    help="compare, check: the block set against today's (default xy)")
    ap.add_argument("--only", nargs="+", help="marginal: the knock-outs whose name holds one of these words")
    ap.add_argument("--lane-minor", action="store_true", help="parts: also the xy parts without vmap")
    args = ap.parse_args()
    commands = {"parts": cmd_parts, "compare": cmd_compare, "marginal": cmd_marginal, "check": cmd_check}
    commands[args.command](args)


if __name__ == "__main__":
    main()
