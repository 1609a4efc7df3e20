"""Episodes as functions of a latent vector (subset simulation's system,
jaxherd.splitting.episodes.LatentEpisodes): the draws z replaces, purity, the
step's bits without it, continuity in z, replay of a sample."""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.scipy.special import ndtr

from jaxherd import attackers, batch, numerics, scenarios, sim
from jaxherd.splitting import episodes
from jaxherd.types import Config, make_params
from jaxherd.validate import ConfigError

CONFIG = Config(dt=0.2, horizon=400, latent_draws=30)  # the fast cell of tests/test_splitting.py
OVERRIDES = dict(beacon_speed=3.0)
LANES = 8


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


def test_latent_draws_zero_carries_no_latent_state():
    """latent_draws = 0 carries no latent state (the step compiles as before: the smoke sweep's
    bits); > 0 starts it at the hash's own draws (the test above: the same segments)."""
    params = scenarios.Scenario.resolve("paper", OVERRIDES, 0.2).params()
    key = batch.episode_key(1, 0, 0)

    def reset(config):
        return jax.eval_shape(lambda k: scenarios.scenario_state("paper", k, config, params), key)

    assert reset(Config(dt=0.2, horizon=400)).latent is None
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
    # A lane's result does not depend on the chunk it ran in.
    odd = system.evaluate(keys[3:4], z[3:4])
    assert odd.score[0] == first.score[3] and odd.outcome[0] == first.outcome[3]


@pytest.mark.slow
def test_first_use_and_the_shared_prefix(system, samples):
    """first_use: a segment's three draws at the period that drew it (State.latent_at), inf where none
    did, the reset's 0. Two samples that differ only in draws first read at or after a cut tau have
    the same path before tau, the same first_use below it and both >= tau on the rest (what makes
    subset simulation's local moves reversible)."""
    keys, z, ext = samples
    ev = system.evaluate(keys, z)
    drawn = np.asarray(ext.final.latent_at)  # [lanes, 10]
    assert drawn.shape == (LANES, 10)
    np.testing.assert_array_equal(np.sum(drawn >= 0, axis=1), np.minimum(ext.final.att_count, 10))
    np.testing.assert_array_equal(ev.first_use[:, 30:], 0.0)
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


@pytest.mark.slow
def test_replay_of_a_sample_is_its_episode(system, samples, tmp_path):
    """A (key, z) saved as a subset failure replays to its outcome and score."""
    keys, z, ext = samples
    i = int(np.argmin(ext.path.min(axis=1)))
    run = dict(scenario="paper", overrides=OVERRIDES, config=dataclasses.asdict(CONFIG), event="breach",
               seed=1, cell=0, lanes=LANES, method="subset")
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
    """latent_draws > 0 with State.latent started from the hash steps a few episodes to the
    bits of latent_draws = 0 (the splitting program, segments drawn)."""
    params = scenarios.Scenario.resolve("paper", OVERRIDES, 0.2).params()
    keys = batch.episode_keys(1, 0, np.arange(4))
    raw = jnp.asarray(jax.random.key_data(keys))
    out = []
    for config in (Config(dt=0.2, horizon=120), Config(dt=0.2, horizon=120, latent_draws=30)):
        states = episodes._reset(keys, config, params, "paper")
        cut = jnp.full(4, config.horizon, jnp.int32)
        out.append(jax.tree.map(np.asarray, episodes.extend_lanes(states, raw, cut, raw, params, config,
                                                                  "breach")))
    (_, path0, steps0, final0, _), (_, path1, steps1, final1, _) = out
    assert np.any(final0.att_count > 0)
    np.testing.assert_array_equal(path0, path1)
    np.testing.assert_array_equal(steps0, steps1)
    for name in ("x_A", "x_D", "outcome", "att_count", "att_angle", "min_J"):
        np.testing.assert_array_equal(getattr(final0, name), getattr(final1, name))
