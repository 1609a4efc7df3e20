"""Splitting (jaxherd.rare): the estimator on a toy with an exact answer, its
settings, ties, checkpoints; the episode scores and replay."""

import itertools
import math

import numpy as np
import pytest

from jaxherd.splitting import ams, episodes, toy
from jaxherd.validate import ConfigError

T, A = 60, 18  # exact probability 2.2e-3


@pytest.fixture(scope="session")
def walk():
    return toy.RandomWalk(T, A)


def test_exact_matches_enumeration():
    T_small, a = 10, 3
    hits = 0
    for steps in itertools.product((1, -1), repeat=T_small):
        hits += np.max(np.cumsum(steps)) >= a
    assert toy.exact(T_small, a) == pytest.approx(hits / 2**T_small, abs=1e-15)


def test_walk_paths_are_the_walk(walk):
    """Roots run to the end: one score per period, the walk's steps are +-1, cut 0 keeps the root key."""
    states, keys = walk.roots(np.arange(5))
    ext = walk.extend(states, keys, np.zeros(5, np.int32), keys)
    assert ext.path.shape == (5, T) and np.all(ext.steps == T)
    x = A - ext.path
    assert np.all(np.abs(np.diff(np.concatenate([np.zeros((5, 1)), x], axis=1), axis=1)) == 1)
    # A branch at period 20 with the same key changes nothing; with a new key, only what follows it.
    same = walk.extend(states, keys, np.full(5, 20, np.int32), keys)
    np.testing.assert_array_equal(same.path, ext.path)
    other = walk.extend(states, keys, np.full(5, 20, np.int32), keys[::-1].copy())
    np.testing.assert_array_equal(other.path[:, :20], ext.path[:, :20])
    assert np.any(other.path[:, 20:] != ext.path[:, 20:])
    np.testing.assert_array_equal(other.branch.x, A - ext.path[:, 19])
    # Continuing a branch state reproduces the rest of the path.
    cont = walk.extend(same.branch, keys, np.full(5, 20, np.int32), keys)
    np.testing.assert_array_equal(cont.path[:, 20:], ext.path[:, 20:])
    assert np.all(np.isinf(cont.path[:, :20])) and np.all(cont.steps == T - 20)


def test_toy_estimate_within_its_interval(walk):
    settings = ams.AMSSettings(particles=50, quantile=0.2, repeats=12, seed=3)
    combined, reps = ams.estimate(walk, settings)
    p = toy.exact(T, A)
    assert combined["p_low"] <= p <= combined["p_high"]
    assert combined["asym_low"] <= p <= combined["asym_high"]
    assert combined["stops"] == ["event"]
    # Each level kills at least k (ties: more); the estimate is the product times the final share.
    for r in reps:
        assert min(r["killed"]) >= settings.kill
        weight = np.prod([1 - k / settings.particles for k in r["killed"]])
        assert r["p_hat"] == pytest.approx(weight * r["final_share"], rel=1e-12)
        assert r["final_share"] > 0 and len(r["failures"]) == round(r["final_share"] * settings.particles)
        assert all(f["score"] <= 0 for f in r["failures"])
    # Branching from stored states steps fewer periods than re-simulating from the roots.
    assert combined["env_steps"] < combined["resim_env_steps"]


def test_failures_replay_to_the_event(walk):
    """A failing particle's (root, branchings) re-simulated from its root reaches the event."""
    settings = ams.AMSSettings(particles=30, quantile=0.2, repeats=1, seed=1)
    _, (rep,) = ams.estimate(walk, settings)
    assert rep["failures"]
    for f in rep["failures"][:5]:
        ext = episodes.replay_state(walk, f["root"], f["branches"])
        assert ext.final.x[0] >= A
        assert f["score"] <= 0


class _Tied:
    """Every particle has the same score path: every level kills them all."""

    horizon = 3

    def roots(self, ids):
        return np.zeros(len(ids)), np.zeros((len(ids), 2), np.uint32)

    def extend(self, states, keys, cut, new_keys):
        n = len(keys)
        return ams.Extension(np.zeros(n), np.ones((n, 3), np.float32), np.full(n, 3), np.zeros(n))


def test_ties_generalised_rule():
    settings = ams.AMSSettings(particles=10, quantile=0.3, repeats=2)
    combined, reps = ams.estimate(_Tied(), settings)
    assert combined["p_hat"] == 0.0 and combined["stops"] == ["extinct"]
    assert all(r["levels"] == 0 for r in reps)


def test_certain_event_stops_at_once(walk):
    combined, reps = ams.estimate(toy.RandomWalk(T, 1), ams.AMSSettings(particles=40, repeats=1))
    assert reps[0]["levels"] == 0 and reps[0]["stop"] == "event"
    assert combined["p_hat"] == reps[0]["final_share"] > 0.5


@pytest.mark.parametrize("kwargs, word", [
    (dict(particles=1), "particles"), (dict(quantile=0.0), "quantile"), (dict(quantile=1.0), "quantile"),
    (dict(repeats=0), "repeats"), (dict(max_levels=10, quantile=0.1, floor=1e-7), "cannot reach"),
])
def test_settings_refused(kwargs, word):
    with pytest.raises(ConfigError, match=word):
        ams.AMSSettings(**kwargs)


def test_stop_below(walk):
    settings = ams.AMSSettings(particles=40, quantile=0.25, repeats=2, stop_below=0.05)
    combined, reps = ams.estimate(walk, settings)
    assert combined["below"] and all(r["reach_upper95"] < 0.05 for r in reps)
    assert all(r["stop"] == "below" for r in reps)


def test_resume_is_bit_identical(walk, tmp_path):
    settings = ams.AMSSettings(particles=30, quantile=0.2, repeats=1, seed=5)
    ref = ams.run_repeat(walk, settings, 0)

    class Kill(Exception):
        pass

    def stop_at_level_4(line):
        if " level 4:" in line:
            raise Kill

    path = tmp_path / "r.pkl"
    with pytest.raises(Kill):
        ams.run_repeat(walk, settings, 0, path, progress=stop_at_level_4)
    resumed = ams.run_repeat(walk, settings, 0, path)
    assert resumed == ref


def test_relative_variance():
    assert ams.relative_variance(10, 0.1, 0.5, 100) == pytest.approx((10 * 0.1 / 0.9 + 1.0) / 100)
    assert math.isinf(ams.relative_variance(3, 0.1, 0.0, 100))


@pytest.mark.slow
def test_toy_coverage(walk):
    """Over 40 independent estimates of 8 repeats each, the t-interval covers the exact value
    about as often as its nominal 95 % (at least 85 %), and the mean of all is within 10 %."""
    p = toy.exact(T, A)
    covered, means = 0, []
    for seed in range(40):
        settings = ams.AMSSettings(particles=50, quantile=0.2, repeats=8, seed=100 + seed)
        combined, _ = ams.estimate(walk, settings)
        covered += combined["p_low"] <= p <= combined["p_high"]
        means.append(combined["p_hat"])
    assert covered >= 34
    assert np.mean(means) == pytest.approx(p, rel=0.1)
