"""Random worlds (jaxherd.worlds), closed-form obstacle motion (jaxherd.world)
and scenario specs (jaxherd.scenarios): property tests over 10,000 sampled
worlds, determinism, one compiled batch for a mixed population, spec errors."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxherd import batch, cli, numerics, scenarios, world, worlds
from jaxherd.types import (
    BOUNCE,
    OBSTACLE_KINDS,
    PARAM_DEFAULTS,
    SINE,
    STATIC,
    STRATEGIES,
    WAYPOINT,
    Config,
    make_params,
)

from conftest import keys_for

WORLDS = 10_000
TOL = 1e-4  # float32 positions of up to ~30 m
CHI2_999 = {4: 18.467, 5: 20.515}  # chi-square critical values at p = 0.001, by degrees of freedom

_sample = jax.jit(jax.vmap(worlds.sample_world, in_axes=(0, None, None)), static_argnums=1)


def spec_value(params, name):
    """(lo, hi) of a range parameter as floats."""
    return tuple(np.broadcast_to(np.asarray(getattr(params, name), np.float64), (2,)))


def wrap(angle):
    """Angles into [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def in_angle_range(angle, lo_hi):
    """Whether ``angle`` lies in the arc [lo, hi] (modulo 2 pi)."""
    lo, hi = lo_hi
    return (np.asarray(angle) - lo) % (2 * np.pi) <= (hi - lo) + TOL


@pytest.fixture(scope="module")
def random_params():
    return scenarios.scenario_params("random")


def _sampled_keys(n: int):
    """The episode keys of the first ``n`` of :func:`sampled`'s worlds."""
    return keys_for(n, seed=5, cell=3)


@pytest.fixture(scope="module")
def sampled(random_params):
    """10,000 random worlds (one vmapped, jitted call) as NumPy arrays."""
    states = _sample(_sampled_keys(WORLDS), Config(), random_params)
    return jax.tree.map(np.asarray, states)


def test_a_path_to_a_spec_works_like_the_name(tmp_path, monkeypatch):
    path = tmp_path / "mine.toml"
    path.write_text(scenarios.SCENARIOS["random"].read_text())
    assert scenarios.load_scenario(str(path)) == scenarios.load_scenario("random")
    monkeypatch.setitem(scenarios.WORLDS, "random", lambda key, config, params: ("random world", key))
    assert scenarios.scenario_state(path, "k", Config(), None) == ("random world", "k")


def test_shipped_specs():
    name, paper = scenarios.load_scenario("paper")
    assert name == "paper"
    for key, value in paper.items():  # the paper spec spells out the defaults
        assert np.allclose(value, PARAM_DEFAULTS[key]), key
    name, rnd = scenarios.load_scenario("random")
    # Every strategy but wander (drawn only where asked for, so the random world keeps its bits).
    assert name == "random" and [s for s in STRATEGIES if rnd[f"w_{s}"] == 0] == ["wander"]
    assert all(rnd[f"w_{s}"] > 0 for s in STRATEGIES if s != "wander")


@pytest.mark.parametrize("body, key", [
    ('[scenario]\nworld = "random"\n[world]\n', "[world]"),
    ('[scenario]\nworld = "random"\ncolour = 1\n', "[scenario] colour"),
    ('[scenario]\nworld = "moon"\n', "[scenario] world"),
    ('[scenario]\nworld = "random"\n[fixed]\nR_x = 1\n', "[fixed] R_x"),
    ('[scenario]\nworld = "random"\n[fixed]\nR_e = [1.0, 0.5]\n', "[fixed] R_e"),
    ('[scenario]\nworld = "random"\n[fixed]\nn_static = [1, 2.5]\n', "[fixed] n_static"),
    ('[scenario]\nworld = "random"\n[fixed]\nT_dist = [4.0, 9.0]\n', "[fixed] T_dist"),
    ('[scenario]\nworld = "paper"\n[fixed]\nw_paper = 0.0\n', "[fixed] w_paper"),
    ('[scenario\nworld = "paper"\n', "not a readable TOML file"),
])
def test_bad_spec_is_one_line_naming_the_key(tmp_path, body, key):
    path = tmp_path / "bad.toml"
    path.write_text(body)
    with pytest.raises(scenarios.ScenarioError) as err:
        scenarios.load_scenario(str(path))
    msg = str(err.value)
    assert len(msg.splitlines()) == 1 and key in msg and str(path) in msg


def test_the_motion_table_is_in_code_order():
    assert tuple(world.MOTIONS) == OBSTACLE_KINDS


def test_unknown_scenario():
    with pytest.raises(ValueError, match="neither a name"):
        scenarios.load_scenario("nowhere")


@pytest.mark.slow
def test_same_key_same_world_different_key_different_world(sampled, random_params):
    again = jax.tree.map(np.asarray, _sample(keys_for(WORLDS, seed=5, cell=3), Config(), random_params))
    for x, y in zip(jax.tree.leaves(sampled), jax.tree.leaves(again), strict=True):
        np.testing.assert_array_equal(x, y)
    for field in ("x_A", "x_P", "x_T", "headings"):
        values = getattr(sampled, field).reshape(WORLDS, -1)
        assert len(np.unique(values, axis=0)) == WORLDS, field  # 10,000 different worlds
    assert len(np.unique(sampled.obstacles.c0[:, 0], axis=0)) == WORLDS


@pytest.mark.slow
def test_no_obstacle_overlaps_a_start_an_area_or_another(sampled, random_params):
    s, p = sampled, random_params
    obs = s.obstacles
    mask = obs.mask
    gap = float(p.obs_gap)
    c = np.asarray(jax.vmap(world.obstacle_centres, in_axes=(0, None))(s.obstacles, 0.0))  # t = 0
    r = obs.radius
    starts = np.concatenate([s.x_A[:, None], s.x_D], axis=1)  # [W, 1 + N, 2]
    d_start = np.linalg.norm(c[:, :, None] - starts[:, None], axis=-1) - r[..., None] - float(p.agent_radius)
    d_P = np.linalg.norm(c - s.x_P[:, None], axis=-1) - r - s.r_P[:, None]
    d_T = np.linalg.norm(c - s.x_T[:, None], axis=-1) - r - s.r_T[:, None]
    d_obs = np.linalg.norm(c[:, :, None] - c[:, None], axis=-1) - r[:, :, None] - r[:, None, :]
    pair = mask[:, :, None] & mask[:, None, :] & ~np.eye(c.shape[1], dtype=bool)
    assert d_start[mask].min() >= gap - TOL
    assert min(d_P[mask].min(), d_T[mask].min()) >= gap - TOL
    assert d_obs[pair].min() >= gap - TOL
    # The rejection sampling rarely gives up: almost every drawn obstacle is placed.
    drawn = sum(np.mean(spec_value(p, f"n_{k}")) for k in OBSTACLE_KINDS)  # mean count drawn
    assert mask.sum(axis=1).mean() >= 0.99 * drawn
    # The areas do not overlap, and the attacker starts clear of the safe area.
    assert (np.linalg.norm(s.x_P - s.x_T, axis=-1) - s.r_P - s.r_T).min() > 0
    assert (np.linalg.norm(s.x_A - s.x_T, axis=-1) - s.r_T).min() > gap


@pytest.mark.slow
def test_moving_obstacles_stay_in_the_arena_for_the_whole_horizon(sampled, random_params):
    """Every obstacle disc inside the arena at every 4th control period of the horizon."""
    cfg, p = Config(), random_params
    times = np.arange(0, cfg.horizon + 1, 4, dtype=np.float32) * np.float32(cfg.dt)
    lo = np.asarray(p.arena_lo) - TOL
    hi = np.asarray(p.arena_hi) + TOL
    obs = jax.tree.map(jnp.asarray, sampled.obstacles)

    @jax.jit
    def extremes(obs):
        def body(carry, t):
            c = jax.vmap(world.obstacle_centres, in_axes=(0, None))(obs, t)
            return (jnp.minimum(carry[0], c), jnp.maximum(carry[1], c)), None

        big = jnp.full(obs.c0.shape, jnp.inf)
        return jax.lax.scan(body, (big, -big), times)[0]

    c_min, c_max = (np.asarray(x) for x in extremes(obs))
    r = sampled.obstacles.radius[..., None]
    mask = sampled.obstacles.mask
    moving = mask & (sampled.obstacles.kind != STATIC)
    assert np.all((c_min - r)[mask] >= lo) and np.all((c_max + r)[mask] <= hi)
    travel = (c_max - c_min).max(axis=-1)
    for kind in (SINE, BOUNCE, WAYPOINT):  # every kind is present and really moves
        on = moving & (sampled.obstacles.kind == kind)
        assert on.sum() > 1000 and np.median(travel[on]) > 1.0, OBSTACLE_KINDS[kind]
    assert np.all(travel[mask & ~moving] == 0)


def test_starts_and_areas_are_inside_their_ranges(sampled, random_params):
    s, p = sampled, random_params
    centre = 0.5 * (np.asarray(p.arena_lo) + np.asarray(p.arena_hi))

    def check(name, value):
        lo, hi = spec_value(p, name)
        assert value.min() >= lo - TOL and value.max() <= hi + TOL, name

    to_P = s.x_P - centre
    check("P_dist", np.linalg.norm(to_P, axis=-1))
    bearing_P = np.arctan2(to_P[:, 1], to_P[:, 0])
    assert in_angle_range(bearing_P[np.linalg.norm(to_P, axis=-1) > 0.1], spec_value(p, "P_bearing")).all()
    P_to_T = s.x_T - s.x_P
    check("T_dist", np.linalg.norm(P_to_T, axis=-1))
    rel_T = np.arctan2(P_to_T[:, 1], P_to_T[:, 0]) - (bearing_P + np.pi)
    assert in_angle_range(rel_T, spec_value(p, "T_bearing")).all()
    P_to_A = s.x_A - s.x_P
    check("A_dist", np.linalg.norm(P_to_A, axis=-1))
    rel_A = np.arctan2(P_to_A[:, 1], P_to_A[:, 0]) - np.arctan2(P_to_T[:, 1], P_to_T[:, 0])
    assert in_angle_range(rel_A, spec_value(p, "A_bearing")).all()
    check("r_P", s.r_P)
    check("r_T", s.r_T)
    check("R_e", s.escape_range)
    check("att_speed", s.speed_fraction)
    assert s.headings.min() >= 0 and s.headings.max() < 2 * np.pi
    # Obstacles: counts and radii per kind.
    kind, mask, r = s.obstacles.kind, s.obstacles.mask, s.obstacles.radius
    for k, name in enumerate(OBSTACLE_KINDS):
        count_lo, count_hi = spec_value(p, f"n_{name}")
        count = np.sum(mask & (kind == k), axis=1)
        assert count.max() <= count_hi and np.mean(count >= count_lo) > 0.99, name
        assert set(np.unique(count).tolist()) == set(range(int(count_lo), int(count_hi) + 1)), name
        rlo, rhi = spec_value(p, "r_static" if k == STATIC else "r_moving")
        assert r[mask & (kind == k)].min() >= rlo - TOL and r[mask & (kind == k)].max() <= rhi + TOL


def ring_and_box(states, p):
    """Per world: every defender in the box; the defenders on a jittered ring."""
    rel = np.asarray(states.x_D) - np.asarray(states.x_P)[:, None]
    n = rel.shape[1]
    in_box = np.all(np.abs(rel) <= float(p.D_box) + TOL, axis=(1, 2))
    lo, hi = spec_value(p, "D_ring")
    radius = np.linalg.norm(rel, axis=-1)
    spacing = wrap(np.diff(np.arctan2(rel[..., 1], rel[..., 0]), axis=1) - 2 * np.pi / n)
    on_ring = (np.all((radius >= lo - TOL) & (radius <= hi + TOL), axis=1)
               & np.all(np.abs(spacing) <= 2 * float(p.D_jitter) + TOL, axis=1))
    return in_box, on_ring


@pytest.mark.slow
def test_defender_layouts(sampled, random_params):
    in_box, on_ring = ring_and_box(sampled, random_params)
    assert np.all(in_box | on_ring)
    assert abs((~on_ring).mean() - float(random_params.D_box_prob)) < 0.03  # a box layout is no ring
    keys = keys_for(WORLDS, seed=5, cell=3)
    ring = random_params._replace(D_box_prob=jnp.float32(0.0))
    assert ring_and_box(_sample(keys, Config(), ring), ring)[1].all()
    box = random_params._replace(D_box_prob=jnp.float32(1.0), D_box=jnp.float32(20.0))
    in_box, on_ring = ring_and_box(_sample(keys, Config(), box), box)
    assert in_box.all() and on_ring.mean() < 0.01


def test_strategy_frequencies_of_10000_worlds_match_the_weights(sampled, random_params):
    counts = np.bincount(sampled.strategy, minlength=len(STRATEGIES))
    w = np.asarray(random_params.weights, np.float64)
    on = w > 0  # every strategy but wander, which is never drawn
    assert np.all(counts[~on] == 0) and on.sum() == len(STRATEGIES) - 1
    expected = WORLDS * w[on] / w.sum()
    stat = np.sum((counts[on] - expected) ** 2 / expected)
    assert stat < CHI2_999[on.sum() - 1], (counts, expected)
    # The same test rejects weights the draws do not follow.
    skew = np.where(np.arange(on.sum()) == 0, 3.0, 1.0)
    wrong = WORLDS * skew / skew.sum()
    assert np.sum((counts[on] - wrong) ** 2 / wrong) > CHI2_999[on.sum() - 1]


@pytest.mark.slow
def test_a_mixed_batch_is_one_compiled_call_and_new_weights_do_not_recompile(sampled, random_params):
    cfg = Config(horizon=25)  # one block of run_batch's lanes: the batch's draws and its one program
    keys = _sampled_keys(4096)  # the sampled fixture's first 4,096 worlds
    params = batch.broadcast_params(random_params, 4096)
    first = batch.run_batch(keys, cfg, params, "random")
    size = batch.run_batch._cache_size()
    counts = np.bincount(np.asarray(first.strategy), minlength=len(STRATEGIES))
    assert np.all(counts[:-1] > 500) and counts[-1] == 0, counts  # all six (not wander) in the one call
    kinds = sampled.obstacles.kind[:4096][sampled.obstacles.mask[:4096]]
    assert set(kinds.tolist()) == set(range(len(OBSTACLE_KINDS)))
    np.testing.assert_array_equal(np.asarray(first.strategy), sampled.strategy[:4096])
    heavier = random_params._replace(weights=random_params.weights.at[STRATEGIES.index("goal")].set(10.0)
                                     .at[STRATEGIES.index("paper")].set(0.0))
    second = batch.run_batch(keys, cfg, batch.broadcast_params(heavier, 4096), "random")
    assert batch.run_batch._cache_size() == size
    counts = np.bincount(np.asarray(second.strategy), minlength=len(STRATEGIES))
    assert counts[0] == 0 and counts[STRATEGIES.index("goal")] > 0.6 * 4096
    assert np.all(np.asarray(second.steps) >= 1)


def test_fold_reflects_into_the_interval_and_is_continuous():
    x = jnp.linspace(-40.0, 40.0, 8001)
    y = np.asarray(world.fold(x, 2.0, 5.0))
    assert y.min() >= 2.0 and y.max() <= 5.0
    assert np.abs(np.diff(y)).max() <= float(x[1] - x[0]) + 1e-5  # speed preserved, no jumps
    np.testing.assert_allclose(y[(np.asarray(x) >= 2) & (np.asarray(x) <= 5)],
                               np.asarray(x)[(np.asarray(x) >= 2) & (np.asarray(x) <= 5)], atol=1e-5)
    assert np.asarray(world.fold(jnp.float32(7.0), 3.0, 3.0)) == 3.0  # empty interval: finite


@pytest.mark.slow
def test_waypoint_position_visits_every_waypoint_at_its_arc_length():
    wp = jnp.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0], [0.0, 4.0]])
    arc = world.arc_lengths(wp)
    np.testing.assert_allclose(arc, [0.0, 3.0, 7.0, 10.0, 14.0], atol=1e-6)
    at = np.concatenate([np.asarray(arc), [28.0]])
    got = np.asarray(jax.vmap(world.waypoint_position, in_axes=(None, None, None, 0))(wp, arc, 2.0, at / 2.0))
    np.testing.assert_allclose(got, np.concatenate([wp, wp[:1], wp[:1]]), atol=1e-5)
    mid = np.asarray(world.waypoint_position(wp, arc, 2.0, 2.5))  # 5 m along: 2 m up the second leg
    np.testing.assert_allclose(mid, [3.0, 2.0], atol=1e-5)
    zeros = jnp.zeros((4, 2))
    still = np.asarray(world.waypoint_position(zeros, world.arc_lengths(zeros), 1.0, 3.0))
    np.testing.assert_array_equal(still, [0.0, 0.0])  # a degenerate polygon: no NaN


def test_from_range_fixed_and_uniform():
    assert float(numerics.from_range(jnp.float32(0.7), jnp.float32(0.8))) == np.float32(0.8)
    np.testing.assert_allclose(numerics.from_range(jnp.array([0.0, 0.5]), jnp.array([1.0, 3.0])), [1.0, 2.0])


def test_range_parameters_accept_a_number_or_a_pair():
    from jaxherd import validate

    for value in (0.8, [0.5, 1.5], [1.0, 1.0]):
        validate.check_value("R_e", value)
    validate.check_value("n_static", [2, 4])
    p = make_params(R_e=[0.5, 1.5], att_speed=0.9)
    assert p.R_e.shape == (2,) and p.att_speed.shape == ()
    with pytest.raises(ValueError, match="whole number"):
        validate.check_value("n_sine", 1.5)
    with pytest.raises(ValueError, match="T_dist"):
        validate.check_random_world({"r_P": [2.0, 10.0]})


def test_cli_runs_a_random_world_names_the_strategy_and_replays_it(tmp_path, capsys, sampled):
    """World 2 of the sampled fixture is episode (seed 5, cell 3, episode 2)."""
    argv = ["run", "--scenario", "random", "--seed", "5", "--cell", "3", "--episode", "2",
            "--horizon", "300", "--json"]
    assert cli.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["strategy"] == STRATEGIES[int(sampled.strategy[2])] and out["scenario"] == "random"
    assert out["escape_range"] == pytest.approx(float(sampled.escape_range[2]))
    assert out["steps"] > 100
    assert cli.main(argv) == 0
    assert json.loads(capsys.readouterr().out) == out  # same key: the same episode
    assert cli.main(["run", "--scenario", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--scenario" in err and "missing.toml" in err


def test_specialised_motions_leave_the_other_kinds_at_their_start(sampled):
    obs = jax.tree.map(lambda x: x[:64], sampled.obstacles)
    t = 7.3
    general = np.asarray(jax.vmap(world.obstacle_centres, in_axes=(0, None))(obs, t))
    some = np.asarray(jax.vmap(lambda o: world.obstacle_centres(o, t, ("static", "sine")))(obs))
    kind = np.asarray(obs.kind)
    moving = np.isin(kind, (BOUNCE, WAYPOINT))
    assert moving.any() and (kind == SINE).any()
    np.testing.assert_array_equal(some[~moving], general[~moving])
    np.testing.assert_array_equal(some[moving], np.asarray(obs.c0)[moving])
    assert not np.allclose(general[moving], np.asarray(obs.c0)[moving])
