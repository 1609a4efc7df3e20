"""Episodes as functions of a latent vector (subset simulation's system,
jaxherd.splitting.episodes.LatentEpisodes): the draws z replaces (the segments', the
reset's, the sensing noise's blocks), purity, the step's bits without it, continuity in
z, replay of a sample."""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.scipy.special import ndtr

from jaxherd import attackers, batch, mismatch, numerics, scenarios, sim
from jaxherd.splitting import episodes
from jaxherd.types import SUCCESS, TIMEOUT, Config, make_params
from jaxherd.validate import ConfigError

from conftest import BREACHY, BREACHY_CONFIG, BREACHY_DT, BREACHY_LANES, BREACHY_SEED

CONFIG = Config(dt=0.2, horizon=400, latent_draws=30, noise=True)  # the fast cell of tests/test_splitting.py
OVERRIDES = dict(beacon_speed=3.0, sense_sigma=0.01)  # under noise: 80 blocks of 5 periods (1 s)
LANES = 8
NOISE = 34  # z[NOISE + b]: noise block b's coordinate (after 30 segment draws and 4 reset draws)


@pytest.fixture(scope="module")
def system():
    params = scenarios.Scenario.resolve("paper", OVERRIDES, 0.2).params()
    return episodes.LatentEpisodes("paper", CONFIG, params, "breach", seed=1, lanes=LANES)


@pytest.fixture(scope="module")
def samples(system):
    keys = system.keys(np.arange(LANES))
    z = np.random.default_rng(0).standard_normal((LANES, system.dim))
    return keys, z, system.run(keys, z)


def test_draw_segment_takes_latent_draws_then_the_hash():
    """Segment 0's draws are Phi(z) (angle 2 pi Phi(z_2), hold from Phi(z_0), no vertex where
    Phi(z_1) >= vertex_prob); a segment past the latent draws is the hash's."""
    params = make_params()
    k0, k1 = jnp.uint32(12345), jnp.uint32(678)
    z = jnp.asarray([-0.3, 2.0, 0.7, 0.1, -1.0, 0.0])
    latent = ndtr(z)
    hold, vertex, angle = attackers.draw_segment(k0, k1, jnp.uint32(0), params, 3, latent)
    phi = [0.5 * (1 + math.erf(float(v) / math.sqrt(2))) for v in z]
    np.testing.assert_allclose(float(angle), 2 * np.pi * phi[2], rtol=1e-6)
    np.testing.assert_allclose(float(hold), 0.5 + phi[0] * 1.5, rtol=1e-6)  # hold_min 0.5, hold_max 2
    assert int(vertex) == -1  # Phi(2) = 0.977 >= vertex_prob 0.5
    for count in (2, 7):  # past the six latent draws: the hash's segment, as without them
        with_latent = attackers.draw_segment(k0, k1, jnp.uint32(count), params, 3, latent)
        hashed = attackers.draw_segment(k0, k1, jnp.uint32(count), params, 3)
        for a, b in zip(with_latent, hashed, strict=True):
            assert np.asarray(a) == np.asarray(b)
    u = numerics.hash_uniform(k0, k1, jnp.arange(6, dtype=jnp.uint32))  # the reset's State.latent
    for count in (0, 1):
        a = attackers.draw_segment(k0, k1, jnp.uint32(count), params, 3, u)
        b = attackers.draw_segment(k0, k1, jnp.uint32(count), params, 3)
        assert all(np.asarray(x) == np.asarray(y) for x, y in zip(a, b, strict=True))


SIGMA = 0.05
TRUE = mismatch.Seen(jnp.asarray([1.0, -2.0]), jnp.asarray([[0.0, 0.0], [3.0, 1.0], [-1.0, 2.0]]))


@jax.jit
def _noise(key, latent):
    """The sensing noise of periods 0 .. 11 ``[12, 4, 2]`` with blocks of 4 periods (``latent [L]``)."""
    seen = jax.vmap(lambda t: mismatch.sensing_noise(key, t, SIGMA, TRUE, latent, 4))(jnp.arange(12))
    true = jnp.concatenate([TRUE.x_A[None], TRUE.x_D])
    return jnp.concatenate([seen.x_A[:, None], seen.x_D], axis=1) - true


def test_a_noise_block_coordinate_redraws_its_periods_only():
    """With latent noise blocks, period t's noise is drawn from the key and the bits of
    coordinate t // 4: the same (key, coordinates) the same bits; a new coordinate b (even
    one float32 step away) new noise in block b's periods and bitwise the same elsewhere;
    past the last block the key's own noise, as without blocks."""
    key = jax.random.key(5)
    u = jnp.asarray([0.3, -1.2], jnp.float32)  # two blocks: periods 0-3 and 4-7
    base = np.asarray(_noise(key, u))
    np.testing.assert_array_equal(base, np.asarray(_noise(key, u)))
    for b in (0, 1):
        near = u.at[b].set(jnp.nextafter(u[b], jnp.float32(np.inf)))
        moved = np.asarray(_noise(key, near))
        inside = np.arange(12) // 4 == b
        np.testing.assert_array_equal(moved[~inside], base[~inside])
        assert np.all(moved[inside] != base[inside])
    unmoved = np.asarray(_noise(key, None))  # without blocks: today's noise, fold_in(key stream, step)
    by_hand = jax.random.normal(jax.random.fold_in(jax.random.fold_in(key, mismatch.NOISE_STREAM), 9), (4, 2))
    np.testing.assert_allclose(unmoved[9], SIGMA * np.asarray(by_hand), atol=1e-6)  # (x + e) - x: rounded
    np.testing.assert_array_equal(base[8:], unmoved[8:])  # past the blocks: the key's own
    assert np.all(base[:8] != unmoved[:8])


def test_noise_blocks_under_the_prior_are_gaussian_of_spread_sigma():
    """Coordinates drawn N(0, 1) give each block i.i.d. noise of mean 0 and std sigma:
    400 coordinates, 4 periods x 8 values each (12,800 draws a block): the mean within
    4 standard errors, the std within 4 of its standard error (1 / sqrt(2 n)), and
    block 0 and block 1 uncorrelated (|r| < 4 / sqrt(n))."""
    u = jax.random.normal(jax.random.key(7), (400, 2), jnp.float32)
    e = np.asarray(jax.vmap(lambda v: _noise(jax.random.key(8), v))(u))  # [400, 12, 4, 2]
    for b in (0, 1):
        x = e[:, 4 * b:4 * b + 4].reshape(-1)
        assert abs(x.mean()) < 4 * SIGMA / np.sqrt(x.size)
        assert abs(x.std() / SIGMA - 1) < 4 / np.sqrt(2 * x.size)
    r = np.corrcoef(e[:, :4].reshape(-1), e[:, 4:8].reshape(-1))[0, 1]
    assert abs(r) < 4 / np.sqrt(e[:, :4].size)


def test_latent_draws_zero_carries_no_latent_state():
    """latent_draws = 0 carries no latent state (the step compiles as before: the smoke sweep's
    bits); > 0 starts it at the hash's own draws (the test above: the same segments)."""
    params = scenarios.Scenario.resolve("paper", OVERRIDES, 0.2).params()
    key = batch.episode_key(1, 0, 0)

    def reset(config):
        return jax.eval_shape(lambda k: scenarios.scenario_state("paper", k, config, params), key)

    assert reset(Config(dt=0.2, horizon=400)).latent is None
    noisy = Config(dt=0.2, horizon=400, noise=True)
    assert reset(noisy).mism.latent is None  # latent_noise_blocks = 0: the noise from the key alone
    blocks = dataclasses.replace(noisy, latent_noise_blocks=3)
    assert reset(blocks).mism.latent.shape == (3,) and reset(blocks).mism.latent.dtype == jnp.float32
    assert reset(CONFIG).latent.shape == (30,) and reset(CONFIG).latent.dtype == jnp.float32
    k0, k1 = np.asarray(jax.random.key_data(key), np.uint32)
    np.testing.assert_array_equal(sim._hash_latent(key, CONFIG),
                                  numerics.hash_uniform(k0, k1, jnp.arange(30, dtype=jnp.uint32)))


@pytest.mark.slow
def test_evaluate_is_pure_and_marks_the_event(system, samples):
    keys, z, ext = samples
    first, again = system.evaluate(keys, z), system.evaluate(keys, z)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    assert first.score.dtype == np.float64 and first.env_steps.dtype == np.int64
    np.testing.assert_array_equal(first.score <= 0, first.outcome == episodes.EVENTS["breach"])
    np.testing.assert_array_equal(first.env_steps, ext.final.step)
    np.testing.assert_array_equal(first.score, ext.path.min(axis=1))
    np.testing.assert_array_equal(first.closest, ext.path.argmin(axis=1))
    np.testing.assert_array_equal(first.outcome, ext.final.outcome)
    # A lane's result does not depend on the chunk it ran in.
    odd = system.evaluate(keys[3:4], z[3:4])
    assert odd.score[0] == first.score[3] and odd.outcome[0] == first.outcome[3]


@pytest.mark.slow  # the module's programs: run's (the samples fixture's) and evaluate's queue
def test_queue_gives_each_sample_runs_bits_in_any_company(system):
    """evaluate's queue (a lane takes the next sample as its episode ends, QUEUE * LANES samples a
    call) gives every sample the bits run's chunks give it: with more samples than a call holds
    (three calls) and in another order (other lane-mates, other calls). LANES is a multiple of the
    CPU's vector width: a lane count that is not (50) puts the last lanes in the vector loop's
    remainder, whose last bits differ (docs/rare.md)."""
    n = 2 * episodes.QUEUE * LANES + 5
    rng = np.random.default_rng(7)
    keys, z = system.keys(np.arange(100, 100 + n)), rng.standard_normal((n, system.dim))
    ext, queued = system.run(keys, z), system.queued(keys, z)
    for got, want in zip(queued, (ext.path.min(axis=1), ext.path.argmin(axis=1), ext.steps, ext.final.outcome,
                                  ext.final.latent_at), strict=True):
        np.testing.assert_array_equal(got, want)
    assert len(np.unique(queued.steps)) > 5  # episodes of many lengths: lanes refilled out of step
    perm = rng.permutation(n)
    for got, want in zip(system.queued(keys[perm], z[perm]), queued, strict=True):
        np.testing.assert_array_equal(got, want[perm])


@pytest.mark.slow  # the module's latent episodes (compiled for the slow tests beside it)
def test_others_inf_puts_samples_ended_by_another_failure_outside_every_level(system, samples):
    """others = "inf": a sample that ends by another failure than the event (a contact, here at 3 x
    the bound) scores inf, every other keeps its running minimum (the same program: no new compile)."""
    keys, z, _ = samples
    params = scenarios.Scenario.resolve("paper", OVERRIDES, 0.2).params()
    other = episodes.LatentEpisodes("paper", CONFIG, params, "breach", seed=1, lanes=LANES, others="inf")
    kept, cut = system.evaluate(keys, z), other.evaluate(keys, z)
    ended = ~np.isin(kept.outcome, [SUCCESS, TIMEOUT, episodes.EVENTS["breach"]])
    assert ended.any() and (~ended).any()
    np.testing.assert_array_equal(cut.score, np.where(ended, np.inf, kept.score))
    np.testing.assert_array_equal(cut.outcome, kept.outcome)
    with pytest.raises(ConfigError, match="others: must be one of keep, inf"):
        episodes.LatentEpisodes("paper", CONFIG, params, "breach", others="drop")


@pytest.mark.slow
def test_first_use_and_the_shared_prefix(system, samples):
    """first_use: a segment's three draws at the period that drew it (State.latent_at), inf where none
    did, the reset's 0, noise block b's its first period 5 b (inf past the episode). Two samples
    that differ only in draws first read at or after a cut tau have the same path before tau, the
    same first_use below it and both >= tau on the rest (what makes subset simulation's local moves
    reversible)."""
    keys, z, ext = samples
    ev = system.evaluate(keys, z)
    drawn = np.asarray(ext.final.latent_at)  # [lanes, 10]
    assert drawn.shape == (LANES, 10)
    np.testing.assert_array_equal(np.sum(drawn >= 0, axis=1), np.minimum(ext.final.att_count, 10))
    np.testing.assert_array_equal(ev.first_use[:, 30:NOISE], 0.0)
    blocks = 5.0 * np.arange(80)
    np.testing.assert_array_equal(ev.first_use[:, NOISE:],
                                  np.where(blocks[None] < ext.final.step[:, None], blocks[None], np.inf))
    np.testing.assert_array_equal(ev.first_use[:, :30:3], np.where(drawn >= 0, drawn, np.inf))
    assert np.all(ev.first_use[:, 1:30] >= ev.first_use[:, :29])  # segments are drawn in order
    tau = np.where(drawn[:, 1] >= 0, drawn[:, 1], drawn[:, 0])  # cut at the second segment, or the first
    assert np.all(tau > 0)
    late = ev.first_use >= tau[:, None]
    other = np.where(late, np.random.default_rng(1).standard_normal(z.shape), z)
    moved = system.run(keys, other)
    before = np.arange(CONFIG.horizon)[None] < tau[:, None]
    np.testing.assert_array_equal(np.where(before, moved.path, 0.0), np.where(before, ext.path, 0.0))
    again = system.evaluate(keys, other).first_use
    np.testing.assert_array_equal(again[~late], ev.first_use[~late])
    assert np.all(again[late] >= np.broadcast_to(tau[:, None], late.shape)[late])
    assert np.any(moved.path != ext.path)


@pytest.mark.slow
def test_latent_state_sets_draws_and_traits(system, samples):
    keys, z, ext = samples
    np.testing.assert_allclose(ext.final.latent, np.asarray(ndtr(z[:, :30])), rtol=1e-6)
    np.testing.assert_allclose(ext.final.headings, 2 * np.pi * np.asarray(ndtr(z[:, 32:34])), rtol=1e-5)
    np.testing.assert_array_equal(ext.final.escape_range, np.float32(0.8))  # R_e fixed in the paper scenario
    assert np.any(ext.final.att_count > 0)
    assert system.dim == NOISE + 80 and system.config.latent_noise_period == 5
    np.testing.assert_array_equal(ext.final.mism.latent, z[:, NOISE:].astype(np.float32))


@pytest.mark.slow
def test_a_noise_block_moves_its_periods_only(system, samples):
    """Two samples apart only in noise block b's coordinate share their path bit for bit
    before the block's first period (what makes a move local in time reversible) and part
    in it; noise_first_use is b * 5 where the episode lasts past it."""
    keys, z, ext = samples
    b = 2
    moved = z.copy()
    moved[:, NOISE + b] += 0.01
    other = system.run(keys, moved)
    np.testing.assert_array_equal(other.path[:, :5 * b], ext.path[:, :5 * b])
    long = ext.final.step > 5 * b + 5
    assert long.sum() >= LANES // 2
    assert all(np.any(other.path[i, 5 * b:] != ext.path[i, 5 * b:]) for i in np.flatnonzero(long))
    first = episodes.noise_first_use(system.config, ext.final.step)
    assert first.shape == (LANES, 80) and first[0, 3] == 15.0
    np.testing.assert_array_equal(np.isinf(first), 5 * np.arange(80)[None] >= ext.final.step[:, None])


@pytest.mark.slow
def test_a_small_change_of_z_moves_the_score_a_little(system, samples):
    """Continuity where no outcome switches: a 1e-3 change of the first heading's angle draw
    changes the score of some sample, and of none by much."""
    keys, z, ext = samples
    base = system.evaluate(keys, z)
    moved = z.copy()
    moved[:, 2] += 1e-3
    near = system.evaluate(keys, moved)
    same = near.outcome == base.outcome
    assert same.sum() >= LANES - 2
    delta = np.abs(near.score - base.score)[same & np.isfinite(base.score)]
    assert np.any(delta > 0) and np.all(delta < 0.05)


@jax.jit
def _law_noise(key, latent, t):
    """Sensing noise ``[4, 2]`` of period ``t`` under the rotation law (``latent [L]``, blocks of 4
    periods) and under the normal law (``latent [L, 4, 2]``, blocks of one period)."""
    def one(law, lat, period):
        seen = mismatch.sensing_noise(key, t, SIGMA, TRUE, lat, period, law)
        return jnp.concatenate([seen.x_A[None], seen.x_D]) - jnp.concatenate([TRUE.x_A[None], TRUE.x_D])
    return one("rotation", latent[0], 4), one("normal", latent[1], 1)


def test_rotation_and_normal_laws():
    """The rotation law turns block b's noise by its coordinate t: t = 0 is the draw without
    blocks, t = pi / 2 the second stream's, any t the pair rotated (so a small change of t is a
    small change of the noise); past the blocks the key's own draw. The normal law reads period
    t's noise from z itself (sigma z[t]) and, past the blocks, the key's own draw."""
    key = jax.random.key(5)
    normals = jax.random.normal(jax.random.key(6), (3, 4, 2), jnp.float32)
    plain = [np.asarray(_noise(key, None))[t] for t in range(12)]
    stream = jax.random.fold_in(jax.random.fold_in(key, mismatch.NOISE_STREAM),
                                mismatch.NOISE_ROTATION_STREAM)
    turned = jnp.full(2, 0.7, jnp.float32)
    for t in (1, 6):
        e1 = SIGMA * np.asarray(jax.random.normal(jax.random.fold_in(stream, t), (4, 2)))
        mixed = np.cos(0.7) * plain[t] + np.sin(0.7) * e1
        for angle, want in ((0.0, plain[t]), (np.pi / 2, e1), (0.7, mixed)):
            rot, _ = _law_noise(key, (jnp.full(2, angle, jnp.float32), normals), t)
            np.testing.assert_allclose(np.asarray(rot), want, atol=2e-7)
    for t in (0, 2):  # the normal law's three blocks: periods 0, 1, 2
        _, nor = _law_noise(key, (turned, normals), t)
        np.testing.assert_allclose(np.asarray(nor), SIGMA * np.asarray(normals[t]), atol=2e-7)
    _, nor = _law_noise(key, (turned, normals), 3)
    rot, _ = _law_noise(key, (turned, normals), 9)  # the rotation law's two blocks: periods 0 .. 7
    np.testing.assert_allclose(np.asarray(nor), plain[3], atol=2e-7)
    np.testing.assert_allclose(np.asarray(rot), plain[9], atol=2e-7)
    with pytest.raises(ValueError, match="one period"):
        Config(noise=True, latent_noise_law="normal", latent_noise_blocks=3, latent_noise_period=2)
    with pytest.raises(ValueError, match="latent_noise_law"):
        Config(latent_noise_law="gauss")


def test_normal_law_and_layout_in_z():
    """Under the normal law z holds every period's 2 (N + 1) normals (blocks of one period, first read
    at their period, inf past the episode's end) and latent_state reshapes them into Mismatch.latent;
    the paper layout in z appends its 18 uniforms' coordinates, and the layout the key draws is
    paper_obstacles' with those uniforms given; the random world's layout is refused in z."""
    params = scenarios.Scenario.resolve("paper", OVERRIDES, 0.2).params()
    short = dataclasses.replace(CONFIG, horizon=6)
    system = episodes.LatentEpisodes("paper", short, params, "breach", noise_law="normal", layout_in_z=True)
    blocks, width = short.horizon, 2 * (short.N + 1)
    assert system.config.latent_noise_period == 1 and episodes.noise_width(system.config) == width == 8
    assert system.dim == NOISE + blocks * width + scenarios.PAPER_LAYOUT_DRAWS
    first = episodes.noise_first_use(system.config, np.array([3, 6]))
    assert first.shape == (2, blocks * width)
    np.testing.assert_array_equal(first[0, :3 * width], np.repeat(np.arange(3.0), width))
    assert np.all(np.isinf(first[0, 3 * width:])) and np.all(np.isfinite(first[1]))
    key = jax.random.key(3)
    z = jax.random.normal(jax.random.key(4), (system.dim,))
    state = jax.jit(lambda k, x: episodes.latent_state(scenarios.paper_state(k, system.config, params), x,
                                                       system.config, params))(key, z)
    np.testing.assert_array_equal(np.asarray(state.mism.latent),
                                  np.asarray(z[NOISE:NOISE + blocks * width].reshape(blocks, 4, 2)))
    k = len(scenarios.PAPER_OBSTACLES)
    u = numerics.uniform_rows(jax.random.split(key), 2 * k, params.V_A.dtype)
    obstacles = jax.jit(lambda k, layout: scenarios.paper_obstacles(k, CONFIG, params, layout))
    by_key = jax.jit(lambda k: scenarios.paper_obstacles(k, CONFIG, params))(key)
    given = obstacles(jax.random.key(99), jnp.concatenate([u[0], u[1, :k]]))
    for a, b in zip(jax.tree.leaves(by_key), jax.tree.leaves(given), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    random = scenarios.Scenario.resolve("random", OVERRIDES, 0.2).params()
    random = episodes.stratum_params(random, "paper")
    with pytest.raises(ConfigError, match="latent_layout: only the paper world"):
        episodes.LatentEpisodes("random", CONFIG, random, "breach", layout_in_z=True)


def test_strata_and_refusals():
    params = scenarios.Scenario.resolve("paper", {}, 0.05).params()
    assert [(s.strategy, s.method) for s in episodes.latent_strata(params)] == [("paper", "subset")]
    vertex = episodes.stratum_params(params, "vertex")
    with pytest.raises(ConfigError, match="z moves no stratum"):
        episodes.latent_strata(vertex)
    ranged = vertex._replace(R_e=jnp.asarray([0.6, 1.0]))
    assert episodes.latent_moves("vertex", ranged) == ("escape_range",)
    assert episodes.latent_moves("dash", params) == ("headings",)
    mixed = params._replace(weights=params.weights.at[3].set(1.0))  # paper and dash
    with pytest.raises(ConfigError, match="one stratum"):
        episodes.LatentEpisodes("paper", CONFIG, mixed, "breach")
    with pytest.raises(ValueError, match="latent_draws"):
        Config(latent_draws=-1)
    with pytest.raises(ValueError, match="latent_noise_period"):
        Config(latent_noise_period=0)
    with pytest.raises(ValueError, match="latent_noise_blocks needs noise"):
        Config(latent_noise_blocks=2)
    # Under sensing noise z moves every stratum (its noise blocks), none without.
    noisy_vertex = vertex._replace(sense_sigma=jnp.asarray(0.01))
    assert episodes.latent_moves("vertex", noisy_vertex, Config(noise=True)) == ("noise",)
    assert episodes.latent_moves("vertex", noisy_vertex) == ()
    assert episodes.noise_blocks(Config(noise=True, dt=0.05, horizon=4001), noisy_vertex) == (201, 20)
    assert episodes.noise_blocks(Config(dt=0.05), noisy_vertex) == (0, 20)
    noisy_paper = scenarios.Scenario.resolve("paper", OVERRIDES, 0.2).params()
    assert episodes.LatentEpisodes("paper", CONFIG, noisy_paper, "breach").dim == NOISE + 80
    assert episodes.LatentEpisodes("paper", CONFIG, noisy_paper, "breach", noise_in_z=False).dim == NOISE


@pytest.mark.slow
def test_replay_of_a_sample_is_its_episode(system, samples, tmp_path):
    """A (key, z) saved as a subset failure replays to its outcome and score."""
    keys, z, ext = samples
    i = int(np.argmin(ext.path.min(axis=1)))
    run = dict(scenario="paper", overrides=OVERRIDES, config=dataclasses.asdict(CONFIG), event="breach",
               seed=1, cell=0, lanes=LANES, method="subset", noise="latent")  # as rare marks the noise in z
    particle = dict(strategy="paper", repeat=0, root=i, key=keys[i].tolist(), z=z[i].tolist(),
                    score=float(ext.path[i].min()), outcome=int(ext.final.outcome[i]))
    path = tmp_path / "failures.json"
    path.write_text(json.dumps(dict(run=run, particles=[particle])))
    result, config = episodes.replay(path, 0)
    assert config.latent_draws == 30
    assert result.summary["outcome"] == particle["outcome"]
    assert result.summary["score"] == particle["score"]
    assert result.summary["recorded_outcome"] == result.summary["outcome_name"]
    assert len(jax.tree.leaves(result.frames)) > 0


@pytest.mark.slow
def test_latent_draws_from_the_hash_step_as_without():
    """latent_draws > 0 with State.latent started from the hash steps the episodes to the bits
    of latent_draws = 0 (the splitting program, segments drawn). Without latent draws, the
    episodes of conftest's breachy cell (tests/test_splitting.py's fixture): its program, not
    compiled again where that file ran first (the process's jit cache or the run's persistent
    compilation cache)."""
    params = scenarios.Scenario.resolve("paper", BREACHY, BREACHY_DT).params()
    out = []
    for config in (BREACHY_CONFIG, dataclasses.replace(BREACHY_CONFIG, latent_draws=30)):
        system = episodes.Episodes("paper", config, params, "breach", seed=BREACHY_SEED, lanes=BREACHY_LANES)
        states, keys = system.roots(np.arange(BREACHY_LANES))
        out.append(system.extend(states, keys, np.zeros(BREACHY_LANES, np.int32), keys))
    without, with_latent = out
    assert np.any(without.final.att_count > 0)
    np.testing.assert_array_equal(without.path, with_latent.path)
    np.testing.assert_array_equal(without.steps, with_latent.steps)
    for name in ("x_A", "x_D", "outcome", "att_count", "att_angle", "min_J"):
        np.testing.assert_array_equal(getattr(without.final, name), getattr(with_latent.final, name))
