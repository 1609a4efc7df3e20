"""Splitting (jaxherd.rare): the estimator on a toy with an exact answer, its
settings, ties, checkpoints; the episode scores and replay."""

import itertools
import math

import numpy as np
import pytest

from jaxherd.splitting import ams, episodes, toy
from jaxherd.types import BREACH, CONTACT, Config
from jaxherd.validate import ConfigError

from conftest import BREACHY, BREACHY_CONFIG, BREACHY_DT, BREACHY_SEED
from conftest import BREACHY_LANES as LANES

T, A = 60, 18  # exact probability 2.04e-2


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
        assert ext.path.min() == f["score"] <= 0
        assert ext.steps[0] == T and np.all(np.isfinite(ext.path))


class _Tied:
    """Every particle has the same score path: every level kills them all."""

    horizon = 3

    def roots(self, ids):
        return np.zeros(len(ids)), np.zeros((len(ids), 2), np.uint32)

    def extend(self, states, keys, cut, new_keys):
        n = len(keys)
        return ams.Extension(np.zeros(n), np.ones((n, 3), np.float32), np.full(n, 3), np.zeros(n),
                             np.ones((n, 3), bool))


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


def test_repeats_in_lockstep_are_the_repeats_alone(walk, tmp_path):
    """run_repeats extends the levels of several repeats together: each repeat's bits are its
    own whichever repeats run beside it, and a lockstep run killed mid-level resumes to them."""
    settings = ams.AMSSettings(particles=30, quantile=0.2, repeats=3, seed=5)
    alone = [ams.run_repeat(walk, settings, r) for r in range(3)]
    assert ams.run_repeats(walk, settings, range(3)) == alone
    assert ams.run_repeats(walk, settings, [2, 0]) == [alone[2], alone[0]]

    class Kill(Exception):
        pass

    def stop(line):
        if line.startswith("repeat 1 level 4:"):
            raise Kill

    paths = [tmp_path / f"r{r}.pkl" for r in range(3)]
    with pytest.raises(Kill):
        ams.run_repeats(walk, settings, range(3), paths, progress=stop)
    assert ams.run_repeats(walk, settings, range(3), paths) == alone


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
        combined, _ = ams.estimate(toy.RandomWalk(T, A, seed=100 + seed), settings)
        covered += combined["p_low"] <= p <= combined["p_high"]
        means.append(combined["p_hat"])
    assert covered >= 34
    assert np.mean(means) == pytest.approx(p, rel=0.1)


# Episodes: a breach-heavy cell (coarse dt, fast beacons: conftest's BREACHY) keeps these small;
# every program below is compiled once for the session (one lane count, one particle count).


@pytest.fixture(scope="session")
def breachy():
    """The cell's systems by name and their first LANES root episodes, each run to its end."""
    from jaxherd import scenarios

    params = scenarios.Scenario.resolve("paper", BREACHY, BREACHY_DT).params()
    systems = {event: episodes.Episodes("paper", BREACHY_CONFIG, params, event, seed=BREACHY_SEED,
                                        lanes=LANES) for event in ("breach", "contact")}
    systems["judgment"] = episodes.Episodes("paper", BREACHY_CONFIG, params, "breach", seed=BREACHY_SEED,
                                            lanes=LANES,
                                            score="judgment")
    states, keys = systems["breach"].roots(np.arange(LANES))
    zero = np.zeros(LANES, np.int32)
    roots = {name: system.extend(states, keys, zero, keys) for name, system in systems.items()}
    return systems, states, keys, roots


@pytest.mark.slow
def test_episode_scores_mark_their_event(breachy):
    """A running score is <= 0 exactly where the episode ended by its event, and the
    splitting program steps the episodes as run_batch does."""
    from jaxherd import batch

    systems, _, _, roots = breachy
    n = LANES
    for name, code in (("breach", BREACH), ("contact", CONTACT), ("judgment", BREACH)):
        ext = roots[name]
        outcome = ext.final.outcome
        np.testing.assert_array_equal(ext.path.min(axis=1) <= 0, outcome == code)
        np.testing.assert_array_equal(ext.steps, ext.final.step)
        assert np.all(np.isinf(ext.path[np.arange(n), ext.steps]))  # nothing after the end
        assert 0 < np.sum(outcome == BREACH) < n and np.sum(outcome == CONTACT) > 0
        # The last period of an episode that ended by another outcome scores +inf (its last
        # segment does), that of one that ended by it a finite value <= 0.
        last = ext.path[np.arange(n), ext.steps - 1]
        np.testing.assert_array_equal(np.isinf(last), outcome != code)
    ref = batch.run_batch(batch.episode_keys(BREACHY_SEED, 0, np.arange(n)), BREACHY_CONFIG,
                          batch.broadcast_params(systems["breach"].params, n), "paper", lanes=LANES)
    np.testing.assert_array_equal(np.asarray(ref.outcome), outcome)
    np.testing.assert_array_equal(np.asarray(ref.steps), ext.final.step)


@pytest.mark.slow
def test_episode_branching(breachy):
    """A branch state continued with the same key reproduces the path bit for bit; a fresh key
    changes the future of some lanes but never the past."""
    systems, states, keys, roots = breachy
    system, ext = systems["breach"], roots["breach"]
    cut = np.maximum(ext.steps // 2, 1).astype(np.int32)
    half = system.extend(states, keys, cut, keys)
    np.testing.assert_array_equal(half.path, ext.path)
    np.testing.assert_array_equal(half.branch.step, cut)
    cont = system.extend(half.branch, keys, cut, keys)
    t = np.arange(system.horizon)[None]
    np.testing.assert_array_equal(np.where(t >= cut[:, None], cont.path, np.inf),
                                  np.where(t >= cut[:, None], ext.path, np.inf))
    np.testing.assert_array_equal(cont.steps, ext.steps - cut)
    fresh = system.extend(half.branch, keys, cut, keys[::-1].copy())
    past = t < cut[:, None]
    assert np.all(np.isinf(fresh.path[past]))
    assert np.any(fresh.path[~past] != cont.path[~past])


@pytest.mark.slow
def test_episode_repeats_in_lockstep_are_the_repeats_alone(breachy):
    """The same on episodes: a lane's result does not depend on the lanes beside it."""
    system = breachy[0]["breach"]
    settings = ams.AMSSettings(particles=LANES, quantile=0.25, repeats=2, seed=1)
    alone = [ams.run_repeat(system, settings, r) for r in range(2)]
    assert ams.run_repeats(system, settings, range(2)) == alone


def test_strata():
    from jaxherd.types import make_params, strategy_weights

    mixed = make_params(w_paper=0.5, w_dash=0.25, w_feint=0.25)
    rows = episodes.strata(mixed)
    assert [(r.strategy, r.weight, r.method) for r in rows] == [
        ("paper", 0.5, "splitting"), ("dash", 0.25, "monte_carlo"), ("feint", 0.25, "splitting")]
    np.testing.assert_array_equal(episodes.stratum_params(mixed, "dash").weights, [0, 0, 0, 1, 0, 0, 0])
    wander = episodes.strata(make_params(w_paper=0.0, w_wander=1.0, w_otp=1.0))
    assert [(r.strategy, r.method) for r in wander] == [("otp", "monte_carlo"), ("wander", "splitting")]
    with pytest.raises(ConfigError, match="no stratum can be split"):
        episodes.strata(make_params(**strategy_weights("vertex")))
    # Under sensing noise every period draws from the key: every stratum is split.
    noisy = make_params(w_paper=0.5, w_dash=0.25, w_feint=0.25, sense_sigma=0.01)
    assert [r.method for r in episodes.strata(noisy, Config(noise=True))] == ["splitting"] * 3
    assert [r.method for r in episodes.strata(noisy.__class__(**{**noisy._asdict(), "sense_sigma": 0.0}),
                                              Config(noise=True))] == [r.method for r in rows]
    vertex = make_params(**strategy_weights("vertex"), sense_sigma=0.01)
    assert episodes.strata(vertex, Config(noise=True))[0].method == "splitting"
    with pytest.raises(ConfigError, match="sense_sigma > 0"):
        episodes.strata(vertex, Config())


@pytest.mark.slow
def test_noise_makes_every_period_a_branch_point():
    """Under sensing noise every stepped period is a branch point, and a branch state continued
    with a fresh key measures other noise: the defenders' future differs, the past does not."""
    from jaxherd import scenarios

    config = Config(dt=0.2, horizon=12, noise=True)
    params = scenarios.Scenario.resolve("paper", dict(sense_sigma=0.01), 0.2, config).params()
    system = episodes.Episodes("paper", config, params, "breach", seed=1, lanes=2)
    states, keys = system.roots(np.arange(2))
    cut = np.full(2, 5, np.int32)
    ext = system.extend(states, keys, cut, keys)
    assert np.all(ext.fresh) and np.all(ext.steps == config.horizon)
    same = system.extend(ext.branch, keys, cut, keys)
    other = system.extend(ext.branch, keys, cut, keys[::-1].copy())
    np.testing.assert_array_equal(same.final.x_D, ext.final.x_D)
    assert np.all(np.abs(other.final.x_D - ext.final.x_D).max(axis=(1, 2)) > 1e-4)


def test_replay_keys():
    keys = episodes.replay_keys([1, 2], [(3, [5, 6]), (5, [7, 8])], 7)
    np.testing.assert_array_equal(keys[:, 0], [1, 1, 1, 5, 5, 7, 7])


@pytest.mark.parametrize("argv, word", [
    (["--event", "timeout"], "event"), (["--particles", "1"], "particles"),
    (["--quantile", "1.5"], "quantile"),
    (["--max-levels", "5", "--floor", "1e-7"], "cannot reach"),
    (["--set", "w_paper=0", "--set", "w_dash=1"], "no stratum can be split"),
    (["--event", "contact", "--score", "judgment"], "score"), (["--score", "J"], "score"),
    (["--set", "sense_sigma=0.01"], "sense_sigma: must be 0 unless --noise"),
])
def test_cli_refuses(argv, word, tmp_path, capsys):
    from jaxherd import cli

    assert cli.main(["rare", "paper", "--out", str(tmp_path / "r"), *argv]) == 2
    err = capsys.readouterr().err
    assert word in err and err.count("\n") == 1


@pytest.mark.slow
def test_cli_resume_and_replay(breachy, tmp_path, capsys):
    """A run, then the same command on the same DIR: every repeat read back, the same summary;
    a failing particle replays to its event."""
    import json

    from jaxherd import cli

    argv = ["rare", "paper", "--dt", "0.2", "--horizon", "400", "--set", "beacon_speed=3", "--particles",
            str(LANES), "--quantile", "0.25", "--repeats", "2", "--lanes", str(LANES), "--seed", "1",
            "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    first = json.loads((tmp_path / "summary.json").read_text())
    assert "repeat 0" in capsys.readouterr().err or first["strata"][0]["levels"] == 0
    assert cli.main(argv + ["--quiet"]) == 0
    assert json.loads((tmp_path / "summary.json").read_text()) == first
    assert cli.main([*argv[:-2], "--repeats", "3", "--out", str(tmp_path)]) == 2
    assert "other settings" in capsys.readouterr().err
    again = tmp_path / "again"  # a fresh run of the same seed: the same bits
    assert cli.main([*argv[:-2], "--out", str(again), "--quiet"]) == 0
    assert json.loads((again / "summary.json").read_text())["strata"] == first["strata"]
    assert (again / "failures.json").read_text() == (tmp_path / "failures.json").read_text()
    res, _ = episodes.replay(tmp_path / "failures.json", 0)
    assert res.summary["outcome_name"] == "breach" and res.summary["score"] <= 0
    assert res.frames.x_A.shape == (400, 2)


def test_branch_cut():
    """The first branch point at or after the first period below the level (1-based periods)."""
    path = np.array([[5.0, 3.0, 2.0, 1.0, 1.0],
                     [5.0, 3.0, 2.0, 1.0, 1.0],
                     [0.5, 9.0, 9.0, 9.0, 9.0]])
    fresh = np.array([[True, True, True, True, True],
                      [False, False, False, True, True],
                      [False, True, False, False, True]])
    np.testing.assert_array_equal(ams.branch_cut(path, fresh, 2.5), [3, 4, 2])


def test_without_last_segment():
    """By hand: the periods after the last branch point before the end score +inf where the
    episode ended by another outcome; a breach, a live lane and an empty stretch keep theirs."""
    from collections import namedtuple

    Final = namedtuple("Final", "step alive outcome")
    path = np.arange(1.0, 7.0)[None].repeat(5, axis=0)
    fresh = np.array([[False, True, False, False, True, False]] * 5)
    fresh[np.arange(5), [4, 4, 5, 4, 2]] = True  # each lane's last stepped period ends it
    start = np.array([0, 0, 0, 3, 2])
    final = Final(step=np.array([5, 5, 6, 5, 2]), alive=np.array([False, False, True, False, False]),
                  outcome=np.array([CONTACT, BREACH, -1, CONTACT, CONTACT]))
    out = np.asarray(episodes.without_last_segment(path, fresh, start, final, "breach"))
    inf = np.inf
    np.testing.assert_array_equal(out, [[1, 2, inf, inf, inf, 6],  # last branch point after period 2
                                        [1, 2, 3, 4, 5, 6],  # ended by the event
                                        [1, 2, 3, 4, 5, 6],  # still running
                                        [1, 2, 3, inf, inf, 6],  # no branch point after its start (3)
                                        [1, 2, 3, 4, 5, 6]])  # started at its end: stepped nothing


def test_in_lanes_pads_to_one_shape():
    shapes = []

    def fn(states, keys, cut, new_keys):
        shapes.append(keys.shape[0])
        n = keys.shape[0]
        path = np.tile(np.asarray(cut, np.float32)[:, None], (1, 2))
        return states, path, cut, states, np.ones((n, 2), bool)

    keys = np.zeros((6, 2), np.uint32)
    ext = ams.in_lanes(fn, 4, np.arange(6), keys, np.arange(6), keys)
    assert shapes == [4, 4]
    np.testing.assert_array_equal(ext.branch, np.arange(6))
    np.testing.assert_array_equal(ext.path[:, 0], np.arange(6))


def test_an_extinct_repeat_bounds_the_estimate_by_its_last_level(walk):
    """An extinct repeat estimates 0; the interval's high end is at least the 95 % bound of the
    probability of the level it reached (its weight before the extinction), not 0."""
    settings = ams.AMSSettings(particles=10, quantile=0.1, repeats=2)
    ids = np.arange(10)
    states, keys = walk.roots(ids)
    run = ams._start(settings, ids, keys, walk.extend(states, keys, np.zeros(10, np.int32), keys))
    run.killed, run.log_weight = [2, 3], -math.inf  # as _plan leaves an extinct repeat
    reach = math.exp(math.log1p(-0.2) + math.log1p(-0.3) + 1.645 * math.sqrt(2 * 0.25 / 0.75 / 10))
    assert ams._upper95(run, settings) == pytest.approx(reach)
    rep = dict(p_hat=0.0, rel_var=1.0, levels=2, env_steps=10, resim_env_steps=10)
    both = ams.combine([dict(rep, stop="extinct", reach_upper95=reach), dict(rep, stop="event",
                                                                             reach_upper95=0.5)], settings)
    assert both["p_hat"] == 0.0 and both["p_high"] == both["extinct_reach"] == reach
    assert ams.combine([dict(rep, stop="event", reach_upper95=0.5)] * 2, settings)["p_high"] == 0.0
