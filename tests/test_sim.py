import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxherd import batch, geometry, scenarios, sim, world
from jaxherd.types import (
    BREACH,
    COLLISION,
    CONTACT,
    ESCORT,
    GENERAL_STRATEGIES,
    INTRUSION,
    NUMERICAL_FAULT,
    OUTCOMES,
    STRATEGIES,
    SUCCESS,
    TIMEOUT,
    Config,
    make_params,
)

from conftest import keys_for

step_jit = jax.jit(sim.step_frame, static_argnames="config")
LANES = 64  # the vmapped steps' batch: one compile per (config, escort_only) for the whole module


@functools.cache
def vstep(config, escort_only=False):
    """The step vmapped over LANES episodes, the parameters traced and shared: ``f(keys, states, params)``."""
    return jax.jit(jax.vmap(lambda k, s, p: sim.step(k, s, config, p, escort_only=escort_only),
                            in_axes=(0, 0, None)))


def stack_params(*overrides):
    return jax.tree.map(lambda *x: jnp.stack(x), *[make_params(**o) for o in overrides])


def run_steps(key, state, config, params, n, step_fn):
    for _ in range(n):
        state = step_fn(key, state, config, params)[0]
    return state


@pytest.mark.slow
def test_paper_episode_reproduces_the_paper(paper_config):
    """The deterministic paper episode, pinned to what holds on every CPU. The capture counts exactly;
    the end of the escort moves by a period with the instruction set XLA compiles for (its last bits:
    ``XLA_FLAGS=--xla_cpu_max_isa=SSE4_2 | AVX | AVX2`` give 1,511, 1,510 and 1,509 periods, min J
    0.1385, 0.1418 and 0.1439 m, min J-hat 0.044448 m in all three; the machine that pinned it gave
    1,510 and 0.14152 m), so the end is pinned to two periods and min J to 5e-3 m, far below what a
    changed law moves (docs/mutation.md: 1,530 periods without the fence feed-forward)."""
    s = batch.simulate("paper", seed=0, config=paper_config).summary
    assert s["outcome_name"] == "success" and s["breaches"] == 0
    assert abs(s["steps"] - 1510) <= 2 and s["pc_events"] == 12
    assert s["capture_time"] == pytest.approx(6.05, abs=1e-5)
    assert s["escort_time"] == pytest.approx(69.45, abs=0.1 + 1e-4)
    assert s["event_time"] == pytest.approx(75.45, abs=0.1)
    assert s["min_J"] == pytest.approx(0.1415, abs=5e-3)
    assert s["min_J_hat"] == pytest.approx(0.044448, abs=2e-5)


@pytest.mark.slow
def test_corrected_controller_herds_randomised_paper_episodes(batch256):
    oc = np.asarray(batch256["corrected"].outcome)
    assert (oc == SUCCESS).mean() >= 0.95, {OUTCOMES[i]: int((oc == i).sum()) for i in set(oc)}
    ok = oc == SUCCESS
    min_J = np.asarray(batch256["corrected"].min_J)[ok]
    assert np.all(min_J > 0)
    # The margin, not only the outcome: min_J's 5 % quantile is 0.130 m here (0.131 m over 1,000
    # paper episodes); without either normal feed-forward (+l_D_dot, v_Fc . n_out) it is 0.055 or
    # 0.083 m (the ablation: analysis/ablation.py), though those episodes still succeed.
    assert np.quantile(min_J, 0.05) > 0.115, np.quantile(min_J, [0.05, 0.5])
    # the worlds really differ: escort times spread over several seconds
    assert np.ptp(np.asarray(batch256["corrected"].escort_time)[ok]) > 5.0


def test_printed_controller_fails(batch256):
    oc = np.asarray(batch256["printed"].outcome)
    assert (oc == SUCCESS).mean() <= 0.20
    assert (oc == BREACH).mean() >= 0.5  # it fails by letting the attacker through


def test_summary_invariants(batch256, paper_params):
    s = batch256["corrected"]
    ok = np.asarray(s.outcome) == SUCCESS
    assert np.all(np.asarray(s.peak_speed) <= float(paper_params.V_D) * (1 + 1e-5))
    assert np.all(np.asarray(s.min_clearance)[ok] >= float(paper_params.agent_radius))
    np.testing.assert_array_equal(np.asarray(s.breaches)[ok], 0)
    steps = np.asarray(s.steps)[ok]
    total = np.asarray(s.capture_time)[ok] + np.asarray(s.escort_time)[ok]
    np.testing.assert_allclose(total, steps * 0.05, atol=0.051)
    # The episode ended within its last period, and the swept minima stop where it ended.
    every_steps = np.asarray(s.steps) * 0.05
    event_time = np.asarray(s.event_time)
    assert np.all((event_time > every_steps - 0.05 - 1e-4) & (event_time <= every_steps + 1e-4))
    radius = float(paper_params.agent_radius)
    oc = np.asarray(s.outcome)
    assert np.all(np.asarray(s.min_gap)[oc != CONTACT] >= radius)
    np.testing.assert_allclose(np.asarray(s.min_gap)[oc == CONTACT], radius, atol=1e-4)
    np.testing.assert_allclose(np.asarray(s.min_clearance)[oc == COLLISION], radius, atol=1e-4)


@pytest.mark.slow
def test_speed_bounds_along_a_recorded_episode(paper_config):
    res = batch.simulate("paper", seed=3, config=paper_config, record=True)
    f, p = res.frames, res.params
    alive = np.asarray(f.alive)
    x_A = np.asarray(f.x_A)[alive]
    v_A = np.linalg.norm(np.diff(x_A, axis=0), axis=-1) / paper_config.dt
    assert v_A.max() <= float(p.V_A) * (1 + 1e-4)
    assert np.linalg.norm(np.asarray(f.u_D)[alive], axis=-1).max() <= float(p.V_D) * (1 + 1e-5)
    stage = np.asarray(f.stage)[alive]
    assert stage[0] == 0 and stage[-1] == ESCORT and np.all(np.diff(stage) >= 0)
    J = np.asarray(f.J)[alive][stage == ESCORT]
    # The frames come from record_episode, the summary from run_batch: the same
    # steps compiled apart, equal up to rounding that the episode amplifies.
    np.testing.assert_allclose(J.min(), res.summary["min_J"], rtol=1e-3)


@pytest.mark.slow
def test_outcome_codes(paper_config):
    params = stack_params(
        dict(),  # success
        dict(R_e=0.01),  # never evades: runs into a defender
        dict(x_P=[0.0, 4.5]),  # protected area next to the attacker's start
        dict(K_r=0.0, K_r_ect=0.0),  # no obstacle avoidance at all
        dict(beacon_speed=0.0),  # the fence never moves
        dict(alpha_hat=0.41),  # alpha_hat ~ alpha_V: bound ~ 0, fence ~ still
        dict(beacon_speed=2.0),
        dict(beacon_speed_abs=6.0),  # the fence flees at twice the defenders' speed: left behind
    )
    s = batch.run_batch(keys_for(8), paper_config, params, lanes=8)
    got = [OUTCOMES[i] for i in np.asarray(s.outcome)]
    assert got[:6] == ["success", "contact", "intrusion", "collision", "timeout", "timeout"]
    assert got[7] == "breach" and np.asarray(s.breaches)[7] == 1
    assert np.asarray(s.steps)[4] == paper_config.horizon
    assert np.asarray(s.outcome)[2] == INTRUSION and np.asarray(s.capture_time)[2] == np.inf
    assert COLLISION in np.asarray(s.outcome) and CONTACT in np.asarray(s.outcome)
    # Judged in continuous time: the swept minimum distance is the contact radius at the event.
    np.testing.assert_allclose(float(s.min_gap[1]), 0.1, atol=1e-4)
    np.testing.assert_allclose(float(s.min_clearance[3]), 0.1, atol=1e-4)
    assert TIMEOUT in np.asarray(s.outcome)


@pytest.mark.slow
def test_non_finite_state_is_a_numerical_fault(paper_config, paper_params):
    key = batch.episode_key(0, 0, 0)
    s0 = scenarios.paper_state(key, paper_config, paper_params)
    bad = s0._replace(x_A=jnp.array([jnp.nan, 0.0]))
    summary = sim.summarize(run_steps(key, bad, paper_config, paper_params, 5, step_jit), paper_config)
    assert int(summary.outcome) == NUMERICAL_FAULT
    assert int(summary.steps) == 1  # ended at once, then frozen
    assert np.isfinite(float(summary.peak_speed))


@pytest.mark.slow
def test_vmap_equals_loop(paper_config, paper_params):
    """The vmapped step equals the per-episode step, state by state.

    Compared one step at a time from the same states: whole rollouts are
    chaotic (a one-ulp difference from a different fusion grows), so a rollout
    comparison would test the dynamics' sensitivity, not the batching.
    """
    keys = keys_for(LANES, seed=11)
    states = jax.vmap(lambda k: scenarios.paper_state(k, paper_config, paper_params))(keys)
    for t in range(160):  # capture (events, assignments) and the start of the escort
        nxt = vstep(paper_config)(keys, states, paper_params)
        if t % 8 == 0 or t in range(118, 128):
            for i in range(8):
                state_i = jax.tree.map(lambda x, i=i: x[i], states)
                one = step_jit(keys[i], state_i, paper_config, paper_params)[0]
                for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(nxt), strict=True):
                    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b[i], float),
                                               rtol=1e-5, atol=1e-5)
        states = nxt
    assert np.all(np.asarray(states.stage) == ESCORT)


def test_a_short_batch_runs_the_pipeline(paper_params):
    """The fast tier's whole pipeline: run_batch (reset, both lane queues, early exit) over
    160 periods, the capture and the start of the escort, with their invariants."""
    config = Config(horizon=160)
    summary = batch.run_batch(keys_for(8, seed=3), config, batch.broadcast_params(paper_params, 8), lanes=8)
    assert np.all(np.asarray(summary.outcome) == TIMEOUT)
    assert np.all(np.asarray(summary.steps) == config.horizon)
    capture, escort = np.asarray(summary.capture_time), np.asarray(summary.escort_time)
    assert np.all((capture > 0) & (capture < config.horizon * config.dt))  # every formation formed
    # The period that completes the capture is the escort's first: together they fill the horizon.
    np.testing.assert_allclose(capture + escort, config.horizon * config.dt, atol=1e-4)
    assert np.all(np.asarray(summary.min_gap) > float(paper_params.agent_radius))
    assert np.all(np.isfinite(np.asarray(summary.min_J)))


@pytest.mark.slow
def test_jit_and_no_jit_agree(paper_config, paper_params):
    key = batch.episode_key(0, 0, 5)
    s0 = scenarios.paper_state(key, paper_config, paper_params)
    s_escort = run_steps(key, s0, paper_config, paper_params, 135, step_jit)
    assert int(s_escort.stage) == ESCORT
    for start in (s0, s_escort):  # 4 periods from each stage (op by op without jit)
        fast = run_steps(key, start, paper_config, paper_params, 4, step_jit)
        with jax.disable_jit():
            slow = run_steps(key, start, paper_config, paper_params, 4, sim.step_frame)
        for a, b in zip(jax.tree.leaves(fast), jax.tree.leaves(slow), strict=True):
            np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=1e-5, atol=1e-5)


@pytest.mark.slow
def test_new_param_values_do_not_recompile(paper_config):
    keys = keys_for(8, seed=11)
    batch.run_batch(keys, paper_config, stack_params(*[dict()] * 8), lanes=8)  # test_outcome_codes' program
    size = batch.run_batch._cache_size()
    s = batch.run_batch(keys, paper_config, stack_params(*[dict(alpha_hat=0.8, K_p=1.5, eps_P=0.7,
                                                                 beacon_speed=0.5, V_A=1.0)] * 8), lanes=8)
    assert batch.run_batch._cache_size() == size
    assert np.all(np.isfinite(np.asarray(s.escort_time)))


@pytest.mark.slow
def test_same_key_same_episode_different_key_different_world(paper_config, paper_params):
    a = scenarios.paper_state(batch.episode_key(0, 0, 1), paper_config, paper_params)
    b = scenarios.paper_state(batch.episode_key(0, 0, 1), paper_config, paper_params)
    c = scenarios.paper_state(batch.episode_key(0, 0, 2), paper_config, paper_params)
    np.testing.assert_array_equal(a.obstacles.c0, b.obstacles.c0)
    assert not np.allclose(a.obstacles.c0, c.obstacles.c0)
    jit = np.asarray(a.obstacles.c0[:6]) - scenarios.PAPER_OBSTACLES[:, :2]
    assert np.abs(jit).max() <= float(paper_params.obstacle_jitter) + 1e-6


@pytest.mark.slow
def test_exact_layout_without_jitter(paper_config):
    p = make_params(obstacle_jitter=0.0, random_phase=0.0)
    s = scenarios.paper_state(batch.episode_key(0, 0, 1), paper_config, p)
    np.testing.assert_allclose(s.obstacles.c0[:6], scenarios.PAPER_OBSTACLES[:, :2])
    np.testing.assert_allclose(s.obstacles.phase[:6], scenarios.PAPER_OBSTACLES[:, 6])
    assert not bool(s.obstacles.mask[6:].any())


def test_paper_scenario_needs_six_slots():
    with pytest.raises(ValueError, match="M >= 6"):
        scenarios.paper_state(batch.episode_key(0, 0, 0), Config(M=4), make_params())


def test_hungarian_assignment_matches_exact_for_small_N():
    cfg = dataclasses.replace(Config(), N=4, assignment="hungarian")
    from jaxherd import capture
    from jaxherd.geometry import formation_targets
    rng = np.random.default_rng(0)
    x_D = jnp.asarray(rng.uniform(-5, 5, (50, 4, 2)), jnp.float32)
    centres = jnp.asarray(rng.uniform(-1, 1, (50, 2)), jnp.float32)

    @jax.jit
    @jax.vmap
    def both(x, c):
        targets = formation_targets(c, 1.3, 4)
        cost = capture.assignment.travel_cost(x, targets, 3.0)
        hung = capture.assign(cfg, x, targets, 3.0)
        exact = capture.assignment.assign_exact(x, targets, 3.0, 0.0)
        return cost[jnp.arange(4), hung].sum(), cost[jnp.arange(4), exact].sum(), hung

    hung_cost, exact_cost, hung = both(x_D, centres)
    np.testing.assert_allclose(hung_cost, exact_cost, rtol=1e-5)
    assert np.all(np.sort(np.asarray(hung), axis=1) == np.arange(4))  # a permutation


@pytest.mark.slow
def test_no_obstacle_slots():
    from jaxherd import world
    cfg, p = Config(M=0), make_params()
    empty = world.obstacles(jnp.zeros((0, 2)), jnp.zeros(0), jnp.zeros(0, bool))
    s = sim.initial_state(jnp.zeros(2), scenarios.paper_defenders(cfg, p), empty, cfg, p)
    s = run_steps(batch.episode_key(0, 0, 0), s, cfg, p, 3, step_jit)
    assert bool(s.alive) and float(s.min_clearance) == geometry.FAR  # no obstacle anywhere


@pytest.mark.slow
def test_summary_rollout_memory_does_not_grow_with_the_horizon(paper_params):
    # The programs of test_a_short_batch_runs_the_pipeline (160 periods) and test_outcome_codes
    # (4,000): 8 episodes in 8 lanes, compiled there already when the module runs whole.
    keys = keys_for(8)
    params = batch.broadcast_params(paper_params, 8)
    sizes = []
    for horizon in (160, Config().horizon):
        compiled = batch.run_batch.lower(keys, Config(horizon=horizon), params, lanes=8).compile()
        m = compiled.memory_analysis()
        sizes.append((m.temp_size_in_bytes, m.output_size_in_bytes))
    assert sizes[0] == sizes[1]
    assert sizes[0][0] < 1 << 17  # well under 128 KiB for 8 lanes (71,608 bytes)


@pytest.mark.slow
def test_escort_only_step_is_the_whole_step_in_the_escort_stage(paper_config, paper_params):
    # run_batch steps escorting episodes without the capture stage's work: from
    # any escort-stage state the two steps must agree (to rounding), discrete
    # leaves exactly, the next period's obstacle geometry included.
    keys = keys_for(LANES, seed=5)
    full, esc = vstep(paper_config), vstep(paper_config, escort_only=True)
    s = jax.vmap(lambda k: scenarios.paper_state(k, paper_config, paper_params))(keys)
    for _ in range(200):
        s = full(keys, s, paper_params)
    assert bool(jnp.all(s.stage == ESCORT))
    for _ in range(20):
        a, b = full(keys, s, paper_params), esc(keys, s, paper_params)
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
            if jnp.issubdtype(x.dtype, jnp.floating):
                np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-5)
            else:
                np.testing.assert_array_equal(x, y)
        s = a
    geom = jax.vmap(lambda s: world.agent_geometry(s.x_A, s.x_D, s.centres, s.obstacles))(s)
    np.testing.assert_allclose(s.obs_dist, geom[0], rtol=1e-6, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("weights, strategies", [({}, ("paper",)), ({"w_vertex": 1.0}, ("paper", "vertex"))])
def test_the_specialised_step_is_the_general_one_to_rounding(weights, strategies):
    # The specialised step evaluates only the drawn strategies and the world's obstacle kinds;
    # from any state (capture and escort stage) one period agrees with the general step to
    # rounding (XLA fuses the smaller program differently), discrete leaves exactly. The paper
    # world, its one strategy and a mix of two (each lane picks its own of the compiled pair):
    # the general programs are test_vmap_equals_loop's and test_escort_only_step_...'s.
    params = scenarios.scenario_params("paper", **weights)
    general = Config()
    special = batch.specialised_config(general, scenarios.Scenario.load("paper").world, params.weights)
    assert special.strategies == strategies and special.obstacle_kinds == ("static", "sine")
    keys = keys_for(LANES, seed=3)
    s = jax.vmap(lambda k: scenarios.scenario_state("paper", k, general, params))(keys)
    drawn = {STRATEGIES[i] for i in np.asarray(s.strategy).tolist()}
    assert drawn == set(strategies)
    stages, escort_only_compared = set(), False
    for period in range(300):
        a = vstep(general)(keys, s, params)
        if period % 15 == 0:
            # The whole step, and on the lanes in the escort stage the escort-only step run_batch takes.
            escorting = np.asarray(s.stage == ESCORT)
            pairs = [(a, vstep(special)(keys, s, params), np.ones_like(escorting))]
            if escorting.any():
                pairs.append((vstep(general, True)(keys, s, params), vstep(special, True)(keys, s, params),
                              escorting))
            for want, got, lanes in pairs:
                for x, y in zip(jax.tree.leaves(want), jax.tree.leaves(got), strict=True):
                    x, y = np.asarray(x)[lanes], np.asarray(y)[lanes]
                    if jnp.issubdtype(x.dtype, jnp.floating):
                        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-5)
                    else:
                        np.testing.assert_array_equal(x, y)
            stages |= set(np.asarray(s.stage[s.alive]).tolist())
            escort_only_compared = escort_only_compared or len(pairs) == 2
        s = a
    assert stages == {0, 1} and escort_only_compared


def test_a_config_specialises_to_a_subset_in_table_order():
    assert Config(strategies=("vertex", "goal")).strategies == ("vertex", "goal")
    for field, value in (("strategies", ()), ("strategies", ("goal", "vertex")), ("strategies", ("bogus",)),
                         ("obstacle_kinds", ("sine", "static")), ("strategies", ["paper"])):
        with pytest.raises(ValueError, match=f"{field} must be a non-empty subset"):
            Config(**{field: value})
    # Derived from the weights: any row's positive weight counts; none at all falls back to the general step.
    w = np.zeros((3, len(STRATEGIES)), np.float32)
    w[1, 4] = w[2, 0] = 0.5
    assert batch.specialised_config(Config(), "paper", w).strategies == ("paper", "feint")
    none = np.zeros(len(STRATEGIES))
    assert batch.specialised_config(Config(), "paper", none).strategies == Config().strategies
    assert Config().strategies == GENERAL_STRATEGIES == STRATEGIES[:-1] and "wander" not in GENERAL_STRATEGIES
    assert batch.run_config(Config(), "paper", w, specialise=False) == Config()
    # The general step compiles wander only where it is drawn, after the others.
    drawn = w.copy()
    drawn[0, STRATEGIES.index("wander")] = 1.0
    assert batch.run_config(Config(), "paper", drawn, specialise=False) == Config(strategies=STRATEGIES)
    assert batch.with_drawn_strategies(Config(strategies=("dash",)), drawn).strategies == (
        "paper", "dash", "feint", "wander")
    assert batch.run_config(Config(N=4), "paper", w, specialise=True) == Config(
        N=4, strategies=("paper", "feint"), obstacle_kinds=("static", "sine"))
