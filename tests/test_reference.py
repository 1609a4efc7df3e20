"""The jitted JAX step against its plain-NumPy oracle :mod:`jaxherd.reference`, in float64.

Positions and the pursuit-circle centre must agree to 1e-5 (absolute) after
every step, every other float leaf too, and every discrete leaf (stage, slot,
event and segment counters, outcome, aimed vertex, ...) exactly.

From t = 0 each side starts from its own initial state: the oracle builds
the paper episode's from the layout and the reset's uniform draws
(:func:`jaxherd.reference.paper_initial_state`), at N = 3, 4 and 5 and with
the Hungarian assignment.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxherd import (
    assignment,
    attackers,
    capture,
    escort,
    geometry,
    mismatch,
    numerics,
    reference,
    scenarios,
    sim,
    types,
    world,
    worlds,
)
from jaxherd.controllers.dual_stage import DualStageState
from jaxherd.types import CAPTURE, ESCORT, OBSTACLE_KINDS, RUNNING, STRATEGIES, Config, make_params

ATOL = 1e-5
STEPS = 100
START = 140  # in the escort stage: capture completes at step 122 for this key
KEY_SEED = 0

_jit_step = jax.jit(sim.step_frame, static_argnames="config")
_jit_paper_state = jax.jit(scenarios.paper_state, static_argnames="config")
_jit_world = jax.jit(worlds.sample_world, static_argnames="config")
ALL_KINDS = dict(n_static=2, n_sine=2, n_bounce=2, n_waypoint=2)  # every obstacle kind, M = 8


@pytest.fixture(scope="module")
def x64():
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="module")
def params(x64):
    p = make_params(dtype=jnp.float64)
    assert p.V_A.dtype == jnp.float64, "float64 is not enabled"
    return p


@pytest.fixture(scope="module")
def key(x64):
    return jax.random.key(KEY_SEED)


@pytest.fixture(scope="module")
def key_words(key):
    return np.asarray(jax.random.key_data(key))


@pytest.fixture(scope="module")
def initial(key, params):
    return _jit_paper_state(key, Config(), params)


@pytest.fixture(scope="module")
def start_states(key, params, initial):
    """The JAX state at step START of each controller's own rollout."""
    out = {}
    for controller in types.CONTROLLERS:
        config = Config(controller=controller)
        state = initial
        for _ in range(START):
            state, _ = _jit_step(key, state, config, params)
        out[controller] = state
    return out


# --- The oracle's own initial states ------------------------------------------------------
# The reset draws its random parts with jax.random; the oracle takes those draws (uniforms in
# [0, 1)) as inputs and derives everything else itself: layout, traits, areas, slots, geometry.

def paper_draws(key, dtype):
    """The uniform draws behind :func:`jaxherd.scenarios.paper_state` (its use of ``key``, repeated)."""
    k_jitter, k_phase = jax.random.split(key)
    k_s, k_r, k_v, k_h = jax.random.split(jax.random.fold_in(key, 1), 4)

    def u(k, shape=()):
        return np.asarray(jax.random.uniform(k, shape, dtype))

    return dict(jitter=u(k_jitter, (len(scenarios.PAPER_OBSTACLES), 2)),
                phase=u(k_phase, (len(scenarios.PAPER_OBSTACLES),)), strategy=u(k_s),
                escape_range=u(k_r), speed_fraction=u(k_v), headings=u(k_h, (2,)),
                areas=u(jax.random.fold_in(key, 2), (2,)))


def _jstep(key, state, config, params):
    return _jit_step(key, state, config, params)[0]


def assert_agree(jax_state, ref_state, where="", atol=ATOL):
    """Floats to ``atol`` (absolute), everything discrete exactly."""
    got = reference.state_from_jax(jax_state)
    assert set(got) == set(ref_state)
    nested = ("obstacles", "ctrl", "mism")
    leaves = [(name, value, ref_state[name]) for name, value in got.items() if name not in nested]
    for part in nested:
        assert (got[part] is None) == (ref_state[part] is None), f"{part} {where}"
        if got[part] is None:
            continue
        assert set(got[part]) == set(ref_state[part])
        for k, v in got[part].items():
            if isinstance(v, tuple):  # the delay buffer: (attacker, defenders)
                leaves += [(f"{part}.{k}[{i}]", v[i], ref_state[part][k][i]) for i in range(len(v))]
            else:
                leaves.append((f"{part}.{k}", v, ref_state[part][k]))
    for name, value, want in leaves:
        assert (value is None) == (want is None), f"{name} {where}"
        if value is None:  # a part of the state a switch leaves out
            continue
        assert np.shape(value) == np.shape(want), f"{name} {where}"
        assert value.dtype == np.asarray(want).dtype, f"{name} {where}"
        if value.dtype.kind == "f":
            np.testing.assert_allclose(value, want, rtol=0, atol=atol, err_msg=f"{name} {where}")
        else:
            np.testing.assert_array_equal(value, want, err_msg=f"{name} {where}")


def test_the_oracle_imports_nothing_of_what_it_checks():
    """The oracle stays independent: numpy and the standard library only, no jax, no jaxherd."""
    import ast
    from pathlib import Path

    tree = ast.parse(Path(reference.__file__).read_text())
    imported = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import)
                for alias in node.names}
    imported |= {(node.module or "").split(".")[0] for node in ast.walk(tree)
                 if isinstance(node, ast.ImportFrom) and node.level == 0}
    assert not imported & {"jax", "jaxlib", "jaxherd", "optax"}, imported
    assert all(node.level == 0 for node in ast.walk(tree) if isinstance(node, ast.ImportFrom))


def test_constants_match_the_jax_modules():
    assert reference.TINY == numerics.TINY
    assert reference.FAR == geometry.FAR
    assert reference.R_MAX == escort.R_MAX
    assert reference.FLOOR == escort.FLOOR
    assert reference.CROSSING_PENALTY == capture.CROSSING_PENALTY
    assert reference.AVOID_WEIGHT == attackers.AVOID_WEIGHT
    assert [getattr(reference, name.upper()) for name in STRATEGIES] == list(range(len(STRATEGIES)))
    assert [getattr(reference, name.upper()) for name in OBSTACLE_KINDS] == list(range(len(OBSTACLE_KINDS)))
    assert (reference.RUNNING, reference.CAPTURE, reference.ESCORT) == (RUNNING, CAPTURE, ESCORT)
    codes = [getattr(reference, name.upper()) for name in types.OUTCOMES]
    assert codes == list(range(len(types.OUTCOMES)))
    assert reference.PARAM_FIELDS + ("ctrl",) == types.Params._fields  # ctrl: a controller's own
    assert reference.OBSTACLE_FIELDS == types.Obstacles._fields
    assert reference.SUMMARY_FIELDS == types.Summary._fields
    np.testing.assert_array_equal(reference.PAPER_OBSTACLES, scenarios.PAPER_OBSTACLES)
    assert reference.PAPER_ATTACKER_START == scenarios.PAPER_ATTACKER_START
    assert reference.PAPER_DEFENDER_RING == scenarios.PAPER_DEFENDER_RING
    assert reference.PAPER_DEFENDER_BEARINGS == scenarios.PAPER_DEFENDER_BEARINGS
    for n in range(3, 9):
        assert reference._exact_assignment(Config(N=n)) == Config(N=n).exact_assignment


def test_state_from_jax_dtypes(initial):
    s = reference.state_from_jax(initial)
    assert set(s) == set(types.State._fields)
    assert s["x_D"].dtype == np.float64 and s["x_D"].shape == (3, 2)
    assert s["slot"].dtype == np.int32 and s["att_count"].dtype == np.uint32
    assert s["alive"].dtype == bool and s["obstacles"]["mask"].dtype == bool
    assert set(s["obstacles"]) == set(types.Obstacles._fields)
    assert reference.CTRL_FIELDS == DualStageState._fields and s["ctrl"]["slot"].dtype == np.int32


def test_hash_uniform_and_segments_are_exact(x64, params, key_words):
    k0, k1 = (np.uint32(w) for w in key_words)
    counter = np.concatenate([np.arange(3000), 2**32 - 1 - np.arange(100)]).astype(np.uint32)
    want = np.asarray(numerics.hash_uniform(jnp.uint32(k0), jnp.uint32(k1), counter))
    got = reference.hash_uniform(k0, k1, counter)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, want)

    draw = jax.jit(jax.vmap(attackers.draw_segment, in_axes=(None, None, 0, None, None)),
                   static_argnums=4)
    hold, vertex, angle = (np.asarray(a) for a in draw(
        jnp.uint32(k0), jnp.uint32(k1), jnp.arange(500, dtype=jnp.uint32), params, 3))
    p = reference._as_params(params)
    for c in range(500):
        h, v, a = reference.draw_segment(k0, k1, np.uint32(c), p, 3)
        assert v == vertex[c]
        assert a == np.float64(angle[c])  # the angle is float32 arithmetic, widened
        assert abs(h - hold[c]) <= 1e-15
    assert {-1, 0, 1, 2} <= set(vertex.tolist())


@pytest.mark.parametrize("n", [3, 4, 5])
def test_assign_exact_matches(x64, n):
    rng = np.random.default_rng(n)
    x_D = rng.uniform(-5.0, 5.0, (150, n, 2))
    targets = rng.uniform(-5.0, 5.0, (150, n, 2))
    # An exact tie (every path of length exactly 5, none crossing): first argmin = identity.
    x_D[0] = 0.0
    targets[0] = np.array([[5.0, 0.0], [0.0, 5.0], [-5.0, 0.0], [0.0, -5.0], [3.0, 4.0]])[:n]
    if n == 3:
        # A tie that is not the identity: defender 0 stands on target 2; defenders 1 and 2 stand
        # together, 5 m (exactly) from targets 0 and 1, and their paths share a start, so they never
        # cross: [2, 0, 1] and [2, 1, 0] tie exactly, and the first in lexicographic order wins.
        x_D[1] = [[-3.0, 4.0], [0.0, 0.0], [0.0, 0.0]]
        targets[1] = [[3.0, 4.0], [0.0, 5.0], [-3.0, 4.0]]
    fn = jax.jit(jax.vmap(assignment.assign_exact, in_axes=(0, 0, None, None)))
    want = np.asarray(fn(x_D, targets, 3.0, capture.CROSSING_PENALTY))
    got = np.stack([reference.assign_exact(x_D[b], targets[b], 3.0) for b in range(len(x_D))])
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got[0], np.arange(n))
    if n == 3:
        np.testing.assert_array_equal(got[1], [2, 0, 1])


def test_segments_cross_matches_the_package(x64):
    # Written apart (Cramer's rule vs the sides of the ends): the same verdict on random segments,
    # and no crossing for touching, collinear, overlapping or zero-length ones.
    rng = np.random.default_rng(11)
    a, b, c, d = rng.uniform(-1.0, 1.0, (4, 20_000, 2))
    want = np.asarray(assignment.segments_cross(*map(jnp.asarray, (a, b, c, d))))
    np.testing.assert_array_equal(reference.segments_cross(a, b, c, d), want)
    assert 0.1 < want.mean() < 0.5  # both verdicts occur
    o, e, f = np.array([0.0, 0.0]), np.array([2.0, 0.0]), np.array([1.0, 1.0])
    assert reference.segments_cross(o, 2 * f, e, np.array([0.0, 2.0]))  # the diagonals of a square cross
    for seg in ((o, e, e, f), (o, e, np.array([1.0, 0.0]), f), (o, e, np.array([1.0, 0.0]), 3 * e),
                (o, e, f, f), (o, e, np.array([1.0, 0.0]), np.array([1.0, 0.0]))):
        assert not reference.segments_cross(*seg)
        assert not bool(assignment.segments_cross(*map(jnp.asarray, seg)))


@pytest.mark.slow
def test_paper_scenario_from_start(key, key_words, params, initial):
    """100 steps of the capture stage from t = 0 (events and reassignment), the oracle from its
    own initial state."""
    config = Config()
    ref_initial = reference.paper_initial_state(config, params, paper_draws(key, jnp.float64))
    _, ref_states = reference.rollout(key_words, ref_initial, config, params, STEPS)
    state = initial
    for k in range(STEPS):
        state = _jstep(key, state, config, params)
        assert_agree(state, ref_states[k], f"after step {k + 1}")
    assert int(state.pc_events) > 0, "no pursuit-circle event covered"


@pytest.mark.slow
def test_escort_from_step_140(key, key_words, params, start_states):
    """100 escort steps: game layer, plan layer and the attacker's random segments."""
    config = Config()
    state = start_states["corrected"]
    assert int(state.step) == START and int(state.stage) == ESCORT and bool(state.alive)
    ref_state = reference.state_from_jax(state)
    vertices = set()
    for k in range(STEPS):
        state = _jstep(key, state, config, params)
        ref_state = reference.step(key_words, ref_state, config, params)
        assert_agree(state, ref_state, f"after step {START + k + 1}")
        vertices.add(int(ref_state["att_vertex"]))
    assert int(state.att_count) > int(start_states["corrected"].att_count) + 1
    assert -1 in vertices and max(vertices) >= 0, "free and aimed headings not both covered"
    want, got = sim.summarize(state, config), reference.summarize(ref_state, config)
    assert set(got) == set(types.Summary._fields)
    for name in types.Summary._fields:
        np.testing.assert_allclose(got[name], np.asarray(getattr(want, name)), rtol=0, atol=ATOL,
                                   err_msg=name)


@pytest.mark.parametrize("start_from", ["printed", "corrected"])
def test_printed_controller_from_step_140(key, key_words, params, start_states, start_from):
    """The printed controller diverges fast: compare until the episode ends."""
    config = Config(controller="printed")
    state = start_states[start_from]
    assert int(state.stage) == ESCORT and bool(state.alive)
    ref_state = reference.state_from_jax(state)
    for k in range(STEPS):
        state = _jstep(key, state, config, params)
        ref_state = reference.step(key_words, ref_state, config, params)
        assert_agree(state, ref_state, f"after step {START + k + 1}")
        if not bool(state.alive):
            break


def test_finished_episode_is_frozen(key, key_words, params, start_states):
    config = Config()
    dead = start_states["corrected"]._replace(alive=jnp.asarray(False),
                                              outcome=jnp.asarray(types.BREACH, jnp.int32))
    ref_dead = reference.state_from_jax(dead)
    assert_agree(_jstep(key, dead, config, params), ref_dead, "JAX step of a finished episode")
    assert_agree(dead, reference.step(key_words, ref_dead, config, params), "reference step")


@pytest.fixture(scope="module")
def random_params(x64):
    return scenarios.scenario_params("random", dtype=jnp.float64, **ALL_KINDS)


@pytest.fixture(scope="module")
def random_before_escort(key, random_params):
    """A random world with every obstacle kind, 10 steps before its escort starts.

    The capture stage is the same for every strategy (all drive for the
    protected area), so one state serves them all.
    """
    config = Config()
    state = _jit_world(key, config, random_params)
    obs = state.obstacles
    assert set(np.asarray(obs.kind)[np.asarray(obs.mask)].tolist()) == set(range(len(OBSTACLE_KINDS)))
    states = [state]
    while int(states[-1].stage) == CAPTURE:
        assert bool(states[-1].alive) and len(states) < 1000, "the random world never reached the escort"
        states.append(_jstep(key, states[-1], config, random_params))
    return states[-11]


@pytest.mark.slow
def test_obstacle_centres_of_every_kind(random_before_escort):
    obs = random_before_escort.obstacles
    ref_obs = reference.state_from_jax(random_before_escort)["obstacles"]
    times = np.linspace(0.0, 200.0, 801)
    got = np.asarray(jax.jit(jax.vmap(world.obstacle_centres, in_axes=(None, 0)))(obs, times))
    want = np.stack([reference.obstacle_centres(ref_obs, t) for t in times])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert np.ptp(got[:, np.asarray(obs.kind) != types.STATIC], axis=0).min() > 0.5  # they all move


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_random_world_every_strategy(strategy, key, key_words, random_params, random_before_escort):
    """100 steps across the start of the escort, where the strategies differ (wander: in the
    general step with it, as batch.run_config compiles it where it is drawn)."""
    config = Config(strategies=STRATEGIES) if strategy == "wander" else Config()
    state = random_before_escort._replace(strategy=jnp.asarray(STRATEGIES.index(strategy), jnp.int32))
    ref_state = reference.state_from_jax(state)
    for k in range(STEPS):
        state = _jstep(key, state, config, random_params)
        ref_state = reference.step(key_words, ref_state, config, random_params)
        assert_agree(state, ref_state, f"{strategy}, after step {k + 1}")
    assert int(state.stage) == ESCORT and int(state.esc_steps) > 50


# --- The oracle's initial states against the reset, and rollouts at N = 4, 5, Hungarian ---

INIT_ATOL = 1e-12  # float64 on both sides: only the order of a few operations differs
ROLLOUT_STEPS = 200  # the capture stage (122-127 periods) and the first escort periods
RANGED = dict(R_e=[0.4, 1.6], att_speed=[0.6, 1.0], r_P=[2.0, 3.0], r_T=[2.0, 2.5],
              obstacle_jitter=0.3, random_phase=0.0, **dict.fromkeys(types.WEIGHT_PARAMS, 1.0))


@pytest.mark.parametrize("config", [Config(), Config(N=4), Config(N=5, M=6), Config(N=7, M=10)],
                         ids=["N3", "N4", "N5-M6", "N7-M10-hungarian"])
def test_oracle_initial_state_equals_the_reset(x64, params, config):
    states = {}
    for seed in range(3):
        key = jax.random.key(seed)
        ref = reference.paper_initial_state(config, params, paper_draws(key, jnp.float64))
        assert_agree(_jit_paper_state(key, config, params), ref, f"seed {seed}", atol=INIT_ATOL)
        states[seed] = ref
    # the draws matter: the obstacles differ from episode to episode
    assert np.abs(states[0]["obstacles"]["c0"][:6] - states[1]["obstacles"]["c0"][:6]).min() > 1e-4


def test_oracle_initial_state_with_ranged_traits(x64):
    """Ranges for every trait and area radius, every strategy weighted, fixed phases."""
    params = make_params(dtype=jnp.float64, **RANGED)
    config = Config()
    strategies = set()
    for seed in range(12):
        key = jax.random.key(seed)
        ref = reference.paper_initial_state(config, params, paper_draws(key, jnp.float64))
        assert_agree(_jit_paper_state(key, config, params), ref, f"seed {seed}", atol=INIT_ATOL)
        strategies.add(int(ref["strategy"]))
        np.testing.assert_array_equal(ref["obstacles"]["phase"][:6], scenarios.PAPER_OBSTACLES[:, 6])
    assert len(strategies) >= 4, strategies


def test_oracle_initial_state_checks_its_draws(x64, params):
    draws = paper_draws(jax.random.key(0), jnp.float64)
    with pytest.raises(ValueError, match="jitter"):
        reference.paper_initial_state(Config(), params, {**draws, "jitter": draws["jitter"][:5]})
    with pytest.raises(ValueError, match="M >= 6"):
        reference.paper_initial_state(Config(M=5), params, draws)


@pytest.mark.parametrize("config", [Config(N=4), Config(N=5, assignment="hungarian")],
                         ids=["N4", "N5-hungarian"])  # N = 5 and the Hungarian assignment in one program
@pytest.mark.slow
def test_rollout_from_the_oracles_own_state(x64, params, key, key_words, config):
    """200 periods from t = 0, each side from its own initial state: every leaf after every step."""
    state = _jit_paper_state(key, config, params)
    ref_state = reference.paper_initial_state(config, params, paper_draws(key, jnp.float64))
    _, ref_states = reference.rollout(key_words, ref_state, config, params, ROLLOUT_STEPS)
    for k in range(ROLLOUT_STEPS):
        state = _jstep(key, state, config, params)
        assert_agree(state, ref_states[k], f"after step {k + 1}")
    assert int(state.pc_events) > 1 and int(state.stage) == ESCORT and int(state.esc_steps) > 50


def test_assign_hungarian_matches(x64):
    """The oracle's SciPy assignment against the JAX (optax) one on random instances.

    (A minimum-length matching never has two crossing paths, so on instances
    without ties it is also the exact assignment's answer: the paper episodes
    cannot tell the two paths apart, this comparison can.)
    """
    rng = np.random.default_rng(5)
    n = 5
    x_D = rng.uniform(-5.0, 5.0, (150, n, 2))
    targets = rng.uniform(-5.0, 5.0, (150, n, 2))
    want = np.asarray(jax.jit(jax.vmap(assignment.assign_hungarian, in_axes=(0, 0, None)))(x_D, targets, 3.0))
    got = np.stack([reference.assign(Config(N=n, assignment="hungarian"), x_D[b], targets[b], 3.0)
                    for b in range(len(x_D))])
    np.testing.assert_array_equal(got, want)
    assert len({tuple(row) for row in got.tolist()}) > 50  # not one permutation for all


# --- Model mismatch (jaxherd.mismatch): every switch at once, one compiled step ----------------
MISMATCHED = Config(noise=True, delay_max=3, inertia="lag", estimator="alpha_beta")
MISMATCH_VALUES = dict(sense_sigma=0.02, delay=2.0, lag_tau=0.1, accel_max=6.0)


@pytest.fixture(scope="module")
def mismatch_params(x64):
    return make_params(dtype=jnp.float64, **MISMATCH_VALUES)


def noise_draws(key, step, n):
    """The standard normal draws of period ``step`` (:func:`jaxherd.mismatch.sensing_noise`'s stream)."""
    k = jax.random.fold_in(jax.random.fold_in(key, mismatch.NOISE_STREAM), step)
    return np.asarray(jax.random.normal(k, (n + 1, 2), jnp.float64))


@pytest.mark.slow
def test_mismatch_agrees_with_the_oracle(key, key_words, mismatch_params):
    """200 periods from t = 0 under noise, delay, lag with an acceleration limit and the α-β
    filter: every leaf after every step, the oracle given the same noise draws."""
    config, params = MISMATCHED, mismatch_params
    state = _jit_paper_state(key, config, params)
    ref_state = reference.paper_initial_state(config, params, paper_draws(key, jnp.float64))
    assert_agree(state, ref_state, "at reset")
    for k in range(ROLLOUT_STEPS):
        state = _jstep(key, state, config, params)
        ref_state = reference.step(key_words, ref_state, config, params, noise=noise_draws(key, k, config.N))
        assert_agree(state, ref_state, f"after step {k + 1}")
    assert int(state.pc_events) > 1 and int(state.stage) == ESCORT and int(state.esc_steps) > 30


@pytest.mark.slow
def test_inertia_keeps_the_events_exact(key, mismatch_params):
    """Under inertia every period is still a straight line at the velocity flown: the step's
    swept attacker-defender gap equals the gap sampled at dt / 64 along those lines, the
    velocity changes by at most accel_max dt a period, and peak_speed is the speed flown."""
    config, params = MISMATCHED, mismatch_params
    state = _jit_paper_state(key, config, params)
    frames = []
    for _ in range(ROLLOUT_STEPS):
        state, frame = _jit_step(key, state, config, params)
        frames.append(frame)
    x_A = np.stack([np.asarray(f.x_A) for f in frames] + [np.asarray(state.x_A)])
    x_D = np.stack([np.asarray(f.x_D) for f in frames] + [np.asarray(state.x_D)])
    u_D = np.stack([np.asarray(f.u_D) for f in frames])
    np.testing.assert_allclose(x_D[1:] - x_D[:-1], config.dt * u_D, atol=1e-12)  # straight, at u_D
    change = np.linalg.norm(np.diff(u_D, axis=0), axis=-1)
    assert change.max() <= MISMATCH_VALUES["accel_max"] * config.dt * (1 + 1e-9)
    assert change.max() > 0.99 * MISMATCH_VALUES["accel_max"] * config.dt  # the limit binds
    s = np.linspace(0.0, 1.0, 65)[:, None, None, None]
    gap_A = x_A[:-1, None] + s * (x_A[1:, None] - x_A[:-1, None])  # [65, T, 1, 2]
    gap_D = x_D[:-1] + s * (x_D[1:] - x_D[:-1])  # [65, T, N, 2]
    sampled = np.linalg.norm(gap_A - gap_D, axis=-1).min()
    assert float(state.min_gap) <= sampled + 1e-12  # the swept minimum misses nothing
    assert sampled - float(state.min_gap) < 1e-4  # and is what a fine sampling finds
    np.testing.assert_allclose(float(state.peak_speed), np.linalg.norm(u_D, axis=-1).max(), rtol=1e-12)


@pytest.mark.slow
def test_noise_makes_a_branch_diverge(key, params, initial, mismatch_params):
    """A state continued with another key: the same path without noise (the capture-stage
    attacker draws nothing), another one with noise (the splitting estimator's path randomness)."""
    other = jax.random.key(KEY_SEED + 1)
    for config, p, diverges in ((Config(), params, False), (MISMATCHED, mismatch_params, True)):
        start = initial if config == Config() else _jit_paper_state(key, config, p)
        a = b = start
        for _ in range(30):
            a, b = _jstep(key, a, config, p), _jstep(other, b, config, p)
        assert int(a.stage) == CAPTURE
        moved = np.abs(np.asarray(a.x_D) - np.asarray(b.x_D)).max()
        assert (moved > 1e-3) if diverges else (moved == 0.0), (config, moved)


@pytest.mark.slow
def test_a_filtered_attack_replays_through_the_oracle(key, key_words, params, start_states):
    """An open-loop attack under the no-contact filter from step 140, replayed by the oracle with
    its own headings and filter (:func:`jaxherd.reference.no_contact`): every period's positions
    agree, the filter binds (the attack heads for the nearest defender), and so does the end state."""
    from jaxherd import adversary

    config, segments, window = Config(), 4, 60
    state = start_states["corrected"]
    rel = np.asarray(state.x_D - state.x_A)
    at = np.arctan2(rel[:, 1], rel[:, 0])[np.argmin(np.linalg.norm(rel, axis=1))]
    theta = np.array([at, at + np.pi / 2, at, at + np.pi])
    attack_config = adversary.AttackConfig(law="headings", segments=segments, window=window, no_contact=True)
    _, final, frames = adversary.replay_attack(jnp.asarray(theta), key, state, config, params, attack_config)

    p = reference._as_params(params)
    filtered = []

    def no_contact(u, x_A, x_D, u_D):
        v = reference.no_contact(u, x_A, x_D, u_D, p, config.dt)
        filtered.append(not np.allclose(v, u, rtol=0, atol=1e-9))
        return v

    ref_state = reference.state_from_jax(state)
    for k in range(window):
        np.testing.assert_allclose(np.asarray(frames.x_A[k]), ref_state["x_A"], rtol=0, atol=ATOL,
                                   err_msg=f"x_A, period {k}")
        np.testing.assert_allclose(np.asarray(frames.x_D[k]), ref_state["x_D"], rtol=0, atol=ATOL,
                                   err_msg=f"x_D, period {k}")
        heading = theta[min(k * segments // window, segments - 1)]
        u_A = float(p.V_A) * np.array([np.cos(heading), np.sin(heading)])
        ref_state = reference.step(key_words, ref_state, config, params, u_A=u_A, u_A_filter=no_contact)
    assert sum(filtered) >= 5, "the filter never bound"
    assert_agree(final, ref_state, "after the attack")


def test_the_oracle_runs_the_corrected_controller_under_every_name_but_printed():
    """``dual_stage`` is ``corrected`` by another name: the oracle's PPC law and protected-area
    sign follow :attr:`jaxherd.types.Config.variant`, not the literal name."""
    for name in ("dual_stage", "corrected", "printed"):
        config = Config(controller=name)
        assert reference._law(config) == config.law
        assert reference._corrected(config) == (config.variant == "corrected")
