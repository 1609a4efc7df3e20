"""Subset simulation (jaxherd.splitting.subset): the estimator on a Gaussian tail with an exact
answer, its settings, ties, the Au-Beck c.o.v., checkpoints and bits."""

import dataclasses
import math

import numpy as np
import pytest

from jaxherd.splitting import subset
from jaxherd.types import Config
from jaxherd.validate import ConfigError

A, T = (0.6, 0.8, 0.0, 0.0), 4.753424  # P(a . z >= t) = Phi(-t / |a|) = 1.0000e-6


@pytest.fixture(scope="module")
def tail():
    return subset.GaussianTail(A, T)


def test_exact_tail():
    assert subset.exact_tail(A, T) == pytest.approx(1e-6, rel=1e-5)
    assert subset.exact_tail([3.0, 4.0], 5.0) == pytest.approx(0.15865525393145707, rel=1e-12)


@pytest.mark.parametrize("kwargs, word", [
    (dict(particles=1, quantile=0.5), "particles"), (dict(quantile=0.0), "quantile"),
    (dict(quantile=1.0), "quantile"), (dict(particles=15, quantile=0.1), "integer >= 1"),
    (dict(particles=5, quantile=0.1), "integer >= 1"), (dict(repeats=0), "repeats"),
    (dict(max_levels=0), "max_levels"), (dict(accept=1.0), "accept"), (dict(stop_below=1.0), "stop_below"),
    (dict(max_levels=3, floor=1e-7), "cannot reach"), (dict(moves="gibbs"), "moves"),
    (dict(key_moves=1.0), "key_moves"), (dict(key_moves=-0.1), "key_moves"),
    (dict(particles=1000, repeats=2**21, key_moves=0.1), "fresh keys"),
    (dict(particles=100, first=50), "first"), (dict(particles=100, first=200.0), "first"),
    (dict(particles=100, first=2**24, repeats=100, key_moves=0.1), "fresh keys"),
])
def test_settings_refused(kwargs, word):
    with pytest.raises(ConfigError, match=word) as err:
        subset.SubsetSettings(**kwargs)
    assert "\n" not in str(err.value)


def test_chain_lengths_add_up():
    np.testing.assert_array_equal(subset.SubsetSettings(particles=100, quantile=0.1).lengths(), [10] * 10)
    np.testing.assert_array_equal(subset.SubsetSettings(particles=10, quantile=0.3).lengths(), [4, 3, 3])


def test_chain_gamma_by_hand():
    """Two chains of three: lag 1 uncorrelated, lag 2 anti-correlated: gamma = 2 (2/6) (-1);
    chains that never change give 1 + gamma = their length; chains of one sample 0."""
    two = np.array([3, 3])
    assert subset.chain_gamma([1, 1, 0, 0, 0, 1], two) == pytest.approx(-2 / 3)
    assert subset.chain_gamma([1, 1, 1, 0, 0, 0], two) == pytest.approx(2.0)
    assert subset.chain_gamma([1, 0, 1, 1], np.ones(4, int)) == 0.0
    assert subset.chain_gamma([1, 1, 1, 1, 1, 1], two) == 0.0
    assert subset.share_delta2([1, 1, 1, 0, 0, 0], two) == pytest.approx(0.5 / 3 * 3)
    assert math.isinf(subset.share_delta2([0, 0], np.ones(2, int)))


def test_root_gamma_by_hand():
    """Three chains of three, the first two of one root: chain gamma 0.2 (lag 1: 2 (6/9) (-0.8),
    lag 2: 2 (3/9) 1.9), root-grouped (4/3)^2 2 / (9 (4/9)(5/9)) - 1 = 0.6; delta^2 takes the
    larger; i.i.d. samples of distinct roots have root gamma 0."""
    ind, lengths, roots = [1, 0, 1, 1, 0, 1, 0, 0, 0], np.array([3, 3, 3]), [7, 7, 7, 7, 7, 7, 2, 2, 2]
    assert subset.chain_gamma(ind, lengths) == pytest.approx(0.2)
    assert subset.root_gamma(ind, roots) == pytest.approx(0.6)
    assert subset.share_delta2(ind, lengths, roots) == pytest.approx((5 / 9) / 4 * 1.6)
    assert subset.share_delta2(ind, lengths) == pytest.approx((5 / 9) / 4 * 1.2)
    assert subset.root_gamma([1, 0, 1, 0, 0], [0, 1, 2, 3, 4]) == pytest.approx(0.0, abs=1e-12)
    assert subset.root_gamma([1, 1, 1], [0, 0, 1]) == 0.0


@pytest.fixture(scope="module")
def tail_run(tail):
    settings = subset.SubsetSettings(particles=2000, quantile=0.1, repeats=10, seed=3)
    return settings, subset.estimate(tail, settings)


def test_gaussian_tail_within_its_interval(tail_run):
    settings, (combined, reps) = tail_run
    p = subset.exact_tail(A, T)
    assert combined["p_low"] <= p <= combined["p_high"]
    assert combined["asym_low"] <= p <= combined["asym_high"]
    assert combined["stops"] == ["event"] and 0.1 < combined["accept_min"]
    n, ns = settings.particles, settings.seeds
    for r in reps:
        # Level 0's scores are continuous and distinct: its share is exactly p0. A later level's can
        # be more: a rejected move repeats its sample, so copies can tie at b (counted in c).
        assert r["shares"][0] == settings.quantile and all(c >= settings.quantile for c in r["shares"])
        assert r["p_hat"] == pytest.approx(np.prod(r["shares"]) * r["final_share"], rel=1e-12)
        assert np.all(np.diff(r["thresholds"]) < 0) and r["final_share"] >= settings.quantile
        # Level 0 evaluates N samples, each level N - Ns proposals (one env-step each on the toy).
        assert r["env_steps"] == sum(r["level_env_steps"]) == n + r["levels"] * (n - ns)
        assert len(r["rho"]) == len(r["accept"]) == r["levels"]
        assert all(0 < a < 1 for a in r["accept"]) and all(0 < rho < 1 for rho in r["rho"])
        fails = r["failures"]
        assert len(fails) == subset.FAILURES_KEPT and all(f["score"] <= 0 for f in fails)
        assert [f["score"] for f in fails] == sorted(f["score"] for f in fails)
        assert len({(f["root"], tuple(f["z"])) for f in fails}) == len(fails)
        f = fails[0]  # replayable: its z gives its score
        assert subset.GaussianTail(A, T).evaluate(np.array([f["key"]], np.uint32),
                                                  np.array([f["z"]])).score[0] == f["score"]


class _Timed(subset.GaussianTail):
    """The tail of ``a = (0, A)`` with a synthetic first_use: z[i] first read at period i, but the
    last coordinate (a 0 there) only where z[0] > 0 (never where not: inf). It has the prefix property
    (z[0], read first, decides it), and a move cut after period 2 of a sample with z[0] <= 0 changes
    nothing it reads."""

    def __init__(self):
        super().__init__((0.0, *A[:2], 0.0), T)

    def evaluate(self, keys, z):
        first_use = np.tile(np.arange(self.dim, dtype=np.float64), (len(z), 1))
        first_use[np.asarray(z)[:, 0] <= 0, -1] = np.inf
        z = np.asarray(z)
        closest = np.where(z[:, 1] * self.a[1] >= z[:, 2] * self.a[2], 1, 2)  # a "period" of the score
        return super().evaluate(keys, z)._replace(first_use=first_use, closest=closest)


@pytest.mark.parametrize("moves", ["local", "local_own", "local_closest", "local_near"])
def test_local_moves_keep_what_is_read_before_the_cut(moves):
    """A local move changes every coordinate first read at or after its cut tau and none before
    (so the episode up to tau is the same, and the set it changes is the same seen from the
    proposal: reversible); one that changes no coordinate read is accepted without simulating, its
    env-steps counted as saved (local: cuts up to the seeds' last read; local_own: up to the
    sample's own, so none is free here), and the acceptance rate counts the moves simulated and cut
    at or before the period of the current sample's score (not the proposal's: under "local_own"
    some moves cut after it reach a new score later, here). Without first_use the moves are
    global."""
    timed = _Timed()
    settings = subset.SubsetSettings(particles=100, quantile=0.1, moves=moves, seed=2)
    ids = np.arange(100)
    keys, z = timed.keys(ids), np.random.default_rng(0).standard_normal((100, timed.dim))
    run = subset._start(settings, ids, keys, z, timed.evaluate(keys, z))
    level = subset._plan(settings, 0, run)
    assert level.law == moves
    taus, relevant, later = [], 0, 0  # later: cut after the sample's score, the new one reached after it
    for m in range(level.moves):
        on = level.active(m)
        before, first_use = level.z[-1][on], level.first_use[-1][on]
        k, proposed = level.proposal(m)
        full, _, simulate, tau = level._pending
        bound = {"local": timed.dim - 1, "local_own": subset._last_read(first_use),
                 "local_closest": level.closest[-1][on], "local_near": level.closest[-1][on]}[moves]
        assert np.all(tau <= bound)
        cut = first_use >= tau[:, None]
        np.testing.assert_array_equal(full[~cut], before[~cut])
        assert np.all(full[cut] != before[cut])
        np.testing.assert_array_equal(simulate, np.any(cut & np.isfinite(first_use), axis=1))
        np.testing.assert_array_equal(proposed, full[simulate])
        old = level.closest[-1][on]
        relevant += int(np.sum(simulate & (tau <= old)))  # cut at or before the score's period
        level.take(m, timed.evaluate(k, proposed))
        later += int(np.sum(simulate & (tau > old) & (tau <= level.closest[-1][on])))
        taus.extend(tau)
    assert set(taus) == set(range(3 if moves in ("local_closest", "local_near") else timed.dim))
    assert level.saved_env_steps == level.free  # one env-step a sample on the toy
    assert (level.free > 0) == (moves == "local")
    assert level.proposed == relevant and level.env_steps + level.free == settings.particles - settings.seeds
    assert {"local_own": later > 0, "local_closest": later == 0, "local_near": later == 0}.get(moves, True)
    assert subset._plan(subset.SubsetSettings(particles=100, quantile=0.1, moves="local"), 0,
                        subset._start(settings, ids, keys, z, subset.GaussianTail(A, T).evaluate(keys, z))
                        ).law == "global"


@pytest.mark.parametrize("moves", ["local", "local_own", "local_closest", "local_near"])
def test_local_moves_within_the_interval(moves):
    """Local moves on the timed tail: the t interval of 10 repeats covers the exact 1e-6, the
    chains keep moving, the moves that change nothing read are free (and not in the env-steps).
    (Over 100 repeats of N = 1000 the means are 1.08, 1.07, 1.12 and 1.15 x the exact value, global,
    local, local_own, local_closest, standard errors 0.05-0.06: docs/rare.md "Local moves".)"""
    settings = subset.SubsetSettings(particles=1000, quantile=0.1, repeats=10, moves=moves, seed=3)
    combined, reps = subset.estimate(_Timed(), settings)
    p = subset.exact_tail(A, T)
    assert combined["p_low"] <= p <= combined["p_high"]
    assert combined["stops"] == ["event"] and 0.1 < combined["accept_min"]
    n, ns = settings.particles, settings.seeds
    for r in reps:
        assert r["moves"] == moves and all((0 < f < 0.5) if moves == "local" else f == 0 for f in r["free"])
        free = round(sum(r["free"]) * (n - ns))
        assert r["env_steps"] == n + r["levels"] * (n - ns) - free and r["saved_env_steps"] == free
        assert all(d >= ns for d in r["distinct"])


def test_coverage(tail):
    """Over 50 independent estimates of 4 repeats (N = 1000, p0 = 0.1), the t interval covers the exact
    1e-6 about as often as its nominal 95 % (at least 85 %), and the mean of all 200 repeats is within
    3 standard errors of it, give or take the estimator's O(1 / N) bias (+8.7 % at this N over 1000
    repeats: analysis/subset_toy.py, docs/rare.md)."""
    settings = subset.SubsetSettings(particles=1000, quantile=0.1, repeats=4, seed=11)
    res = subset.run_repeats(tail, settings, range(200))
    p = subset.exact_tail(A, T)
    covered = sum(c["p_low"] <= p <= c["p_high"]
                  for c in (subset.combine(res[4 * e:4 * e + 4], settings) for e in range(50)))
    assert covered >= 43
    ph = np.array([r["p_hat"] for r in res])
    assert abs(ph.mean() / p - 1) < 0.15 + 3 * ph.std(ddof=1) / math.sqrt(len(ph)) / p


def test_bits_alone_in_lockstep_and_resumed(tail, tmp_path):
    """A repeat's bits are its index's: the same alone, beside others in any order, rerun, and
    resumed from its checkpoint after a kill mid-run."""
    settings = subset.SubsetSettings(particles=100, quantile=0.1, repeats=3, seed=5)
    alone = [subset.run_repeat(tail, settings, r) for r in range(3)]
    assert subset.run_repeats(tail, settings, range(3)) == alone
    assert subset.run_repeats(tail, settings, [2, 0]) == [alone[2], alone[0]]
    assert alone[0] != alone[1]

    class Kill(Exception):
        pass

    def stop(line):
        if line.startswith("repeat 1 level 3:"):
            raise Kill

    paths = [tmp_path / f"r{r}.pkl" for r in range(3)]
    with pytest.raises(Kill):
        subset.run_repeats(tail, settings, range(3), paths, progress=stop)
    assert subset.run_repeats(tail, settings, range(3), paths) == alone


def test_resume_after_sigkill_mid_checkpoint(tail, tmp_path):
    """A process SIGKILLed half-way through writing repeat 1's first checkpoint (repeat 0's
    written): the rerun resumes repeat 0, redoes repeat 1, and gives the uninterrupted bits."""
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    from jaxherd import faults

    settings = subset.SubsetSettings(particles=100, quantile=0.1, repeats=2, seed=5)
    paths = [tmp_path / f"r{r}.pkl" for r in range(2)]
    script = (f"from pathlib import Path; from jaxherd.splitting import subset; "
              f"subset.run_repeats(subset.GaussianTail({A!r}, {T!r}), subset.{settings!r}, range(2), "
              f"[Path(p) for p in {[str(p) for p in paths]!r}])")
    marker = tmp_path / "once"
    env = dict(os.environ, **{faults.KILL_MID_WRITE_ENV: str(marker), faults.KILL_MATCH_ENV: "r1.pkl"})
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-c", script], env=env, cwd=root, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert marker.exists() and paths[0].exists() and not paths[1].exists()
    assert subset.run_repeats(tail, settings, range(2), paths) == subset.run_repeats(tail, settings, range(2))


def test_stop_below(tail):
    """The stop rule is checked before a level is run: the level whose bound is below P is not
    spent (its share is the extra entry), and the estimate is that of the last level run."""
    settings = subset.SubsetSettings(particles=300, quantile=0.1, repeats=2, stop_below=1e-3)
    combined, reps = subset.estimate(tail, settings)
    assert combined["below"] and all(r["stop"] == "below" for r in reps)
    for r in reps:
        assert r["reach_upper95"] < 1e-3
        assert r["delta2"][0] == pytest.approx(0.9 / (300 * 0.1))  # level 0 is i.i.d.: gamma = 0
        bound = math.exp(sum(math.log(c) for c in r["shares"]) + 1.645 * math.sqrt(sum(r["delta2"])))
        assert r["reach_upper95"] == pytest.approx(bound, rel=1e-12)
        assert len(r["shares"]) == len(r["thresholds"]) == r["levels"] + 1 == 4
        assert r["env_steps"] == 300 + r["levels"] * (300 - 30)  # no episodes for the level not run
        assert r["p_hat"] == pytest.approx(np.prod(r["shares"][:-1]) * r["final_share"], rel=1e-12)


class _Rough:
    """A score that jumps with every move (the fraction of a fast sine of z): deeper levels accept
    fewer and fewer moves, and the event (a score <= 0) never happens."""

    dim = 3

    def keys(self, ids):
        return np.zeros((len(ids), 2), np.uint32)

    def evaluate(self, keys, z):
        n = len(z)
        score = 1e-9 + 0.5 * (1 + np.sin(1e4 * (z[:, 0] + 2 * z[:, 1] + 3 * z[:, 2])))
        return subset.Evaluation(score, np.ones(n, np.int64), np.zeros(n, np.int32))


def test_stuck_chains_claim_no_below():
    """Where a level's chains stop moving the repeat stops as stuck, not "below": the stop rule's
    bound assumes chains that explore their level."""
    settings = subset.SubsetSettings(particles=100, quantile=0.1, repeats=3, stop_below=1e-7)
    combined, reps = subset.estimate(_Rough(), settings)
    for r in reps:
        assert r["stop"] == "stuck" and (r["accept"][-1] == 0 or r["levels"] >= 2)
    assert not combined["below"] and combined["p_high"] >= max(r["reach_upper95"] for r in reps) > 1e-7


class _Keyed(subset.GaussianTail):
    """The event ``a . z + c g(key) >= t``, ``g(key)`` a standard normal hashed from the key's second
    word (the key's part of the episode, which pCN moves of z never change); ``|a| = 1, c = 2``."""

    C = 2.0

    def __init__(self, t):
        super().__init__(A[:2], t, seed=11)

    def g(self, keys):
        from scipy import stats

        h = (np.asarray(keys, np.uint64)[:, 1] * np.uint64(2654435761) + np.uint64(12345)) % np.uint64(2**32)
        return stats.norm.ppf((h.astype(np.float64) + 0.5) / 2.0**32)

    def evaluate(self, keys, z):
        ev = super().evaluate(keys, z)
        return ev._replace(score=ev.score - self.C * self.g(keys))


def _keyed_start(c: float, seed: int, z_seed: int, **more):
    """The keyed toy (C = ``c``), 100 samples a level, half the moves fresh keys (``more``: other
    settings), and its level 0 (z from ``default_rng(z_seed)``): ``(toy, settings, run)``."""
    toy = _Keyed(c)
    settings = subset.SubsetSettings(particles=100, quantile=0.1, key_moves=0.5, seed=seed, **more)
    ids = np.arange(100)
    keys, z = toy.keys(ids), np.random.default_rng(z_seed).standard_normal((100, toy.dim))
    return toy, settings, subset._start(settings, ids, keys, z, toy.evaluate(keys, z))


def _keyed_level():
    """The keyed toy (C = 4), level 0 and the plan of level 1: ``(toy, settings, run, level)``."""
    toy, settings, run = _keyed_start(4.0, seed=4, z_seed=0)
    return toy, settings, run, subset._plan(settings, 0, run, toy.keys)


def test_key_moves_draw_fresh_keys_and_keep_z():
    """A key move proposes the fresh key of a root id drawn from FRESH_IDS with the sample's z, and is
    accepted iff the level holds; an accepted one gives the sample that key and root id, a rejected
    one (or a pCN move) keeps both; the pCN acceptance rate counts pCN moves only."""
    toy, settings, run, level = _keyed_level()
    pcn = 0
    for m in range(level.moves):
        on, fresh = level.active(m), level.refresh[m, level.active(m)]
        before_z, before_key, before_root = level.z[-1][on], level.keys[-1][on], level.root[-1][on]
        k, prop = level.proposal(m)
        low, high = subset.FRESH_IDS
        assert np.all((level.fresh_root[m, on] >= low) & (level.fresh_root[m, on] < high))
        np.testing.assert_array_equal(k[fresh], toy.keys(level.fresh_root[m, on][fresh]))
        np.testing.assert_array_equal(k[~fresh], before_key[~fresh])
        np.testing.assert_array_equal(prop[fresh], before_z[fresh])
        ev = toy.evaluate(k, prop)
        level.take(m, ev)
        ok = ev.score <= level.threshold
        taken = fresh & ok
        fresh_root = level.fresh_root[m, on]
        np.testing.assert_array_equal(level.root[-1][on], np.where(taken, fresh_root, before_root))
        np.testing.assert_array_equal(level.keys[-1][on], np.where(taken[:, None], k, before_key))
        pcn += int(np.sum(~fresh))
    assert level.key_proposed == int(level.refresh.sum()) > 0 and level.proposed == pcn
    assert 0 < level.key_accepted < level.key_proposed


def test_lineages_follow_the_seeds_through_key_moves():
    """Each sample's lineage is the level-0 sample its chain's seed descends from: after one level
    (half its moves fresh keys) every sample of chain c has seed c's level-0 root id as its lineage,
    though accepted key moves gave some other roots; over a repeat the lineages never grow (a level's
    seeds are some of the last's samples) and stay at most the roots; without key moves they are
    the roots."""
    toy, settings, run, level = _keyed_level()
    seed_roots = level.root[0].copy()
    for m in range(level.moves):
        level.take(m, toy.evaluate(*level.proposal(m)))
    subset._apply(settings, run, level)
    np.testing.assert_array_equal(run.lineage, np.repeat(seed_roots, level.lengths))
    assert np.any(run.root != run.lineage) and run.lineages == [100, len(np.unique(seed_roots))]
    deep = dataclasses.replace(settings, particles=200, repeats=2, key_moves=0.3)
    for r in subset.estimate(_Keyed(6.5), deep)[1]:
        lin = r["lineages"]
        assert lin[0] == 200 and len(lin) == len(r["roots"]) == r["levels"] + 1
        assert np.all(np.diff(lin) <= 0) and np.all(np.array(lin) <= np.array(r["roots"]))
        assert lin[-1] < r["roots"][-1]
    for r in subset.estimate(_Keyed(6.5), dataclasses.replace(deep, key_moves=0.0))[1]:
        assert r["lineages"] == r["roots"]


def _keyed_deep(min_lineages: int, levels: int):
    """The keyed toy (C = 6.5) run level by level for up to ``levels`` levels: ``(settings, run)``."""
    toy, settings, run = _keyed_start(6.5, seed=1, z_seed=1, min_lineages=min_lineages)
    for _ in range(levels):
        level = subset._plan(settings, 0, run, toy.keys)
        if level is None:
            break
        for m in range(level.moves):
            level.take(m, toy.evaluate(*level.proposal(m)))
        subset._apply(settings, run, level)
    return settings, run


def test_lineages_group_the_variance_and_stop_a_thin_level():
    """Under key moves a share's grouped gamma counts the samples' lineages, not their roots (a
    fresh key is no fresh ancestry in z): after level 1 the 10 chains hold more roots than
    lineages, and the next share's delta^2 is the lineage-grouped one, which differs from the
    root-grouped one there. A level whose samples descend from fewer than ``min_lineages`` level-0
    samples stops its repeat as stuck though it has roots enough (level 2: 11 roots, 4 lineages):
    at the default 5, not at 1."""
    settings, run = _keyed_deep(5, 1)
    assert run.roots[-1] > run.lineages[-1] == 10 and not run.stop
    subset._plan(settings, 0, run, _Keyed(6.5).keys)
    ind = run.score <= run.thresholds[-1]
    by_lineage = subset.share_delta2(ind, run.lengths, run.lineage)
    assert run.delta2[-1] == by_lineage != subset.share_delta2(ind, run.lengths, run.root)
    _, run = _keyed_deep(5, 2)
    assert (run.level, run.stop, run.roots[-1], run.lineages[-1]) == (2, "stuck", 11, 4)
    assert run.roots[-1] >= settings.min_roots and run.distinct[-1] >= settings.seeds and run.accept[-1] > 0
    _, run = _keyed_deep(1, 2)
    assert (run.level, run.stop, run.lineages[-1]) == (2, "", 4)
    assert subset.SubsetSettings(particles=100, quantile=0.1).least_lineages == subset.MIN_ROOTS == 5
    assert subset.SubsetSettings(particles=100, quantile=0.1, min_lineages=50).least_lineages == 10
    with pytest.raises(ConfigError, match="min_lineages"):
        subset.SubsetSettings(min_lineages=0)


def test_key_moves_within_the_interval():
    """On the keyed toy (p = Phi(-6.5 / sqrt 5) = 1.83e-3, most of its spread in the key) with one
    move in three a fresh key, 10 repeats reach the event and their t interval covers p; the key
    moves are accepted at a rate in (0, 1). (They do not stop the keys collapsing deeper down: a
    fresh key is a draw from the prior, accepted less and less often: docs/rare.md.)"""
    from scipy import stats

    toy = _Keyed(6.5)
    p = float(stats.norm.sf(6.5 / math.sqrt(1 + toy.C**2)))
    settings = subset.SubsetSettings(particles=500, quantile=0.1, repeats=10, seed=5, key_moves=0.3)
    combined, reps = subset.estimate(toy, settings)
    assert combined["stops"] == ["event"] and combined["p_low"] <= p <= combined["p_high"]
    assert all(0 < a < 1 for r in reps for a in r["key_accept"])


def test_few_roots_stuck(tail):
    """At N = 100 (Ns = 10) the toy's level samples descend from fewer and fewer roots (about half
    a level): a level from fewer than min(Ns, MIN_ROOTS) = 5 root samples ends its repeat as stuck,
    with no "below" (whose bound, 1e-12, would otherwise be reached), while its chains still move."""
    settings = subset.SubsetSettings(particles=100, quantile=0.1, repeats=6, stop_below=1e-12, seed=2)
    assert settings.min_roots == subset.MIN_ROOTS == 5
    assert subset.SubsetSettings(particles=30, quantile=0.1).min_roots == 3
    combined, reps = subset.estimate(tail, settings)
    for r in reps:
        assert r["stop"] == "stuck" and r["roots"][-1] < 5 <= min(r["roots"][:-1])
        assert r["roots"][:2] == [100, 10]
        assert len(r["roots"]) == r["levels"] + 1 and min(r["accept"]) > 0
    assert not combined["below"] and combined["p_high"] >= combined["stalled_reach"] > 0


def _level0(scores, thresholds=()):
    """A repeat's level-0 state with the given scores (N = len(scores), roots 0 .. N - 1)."""
    n = len(scores)
    settings = subset.SubsetSettings(particles=n, quantile=0.1, seed=1)
    ev = subset.Evaluation(np.asarray(scores, np.float64), np.ones(n, np.int64), np.zeros(n, np.int32))
    run = subset._start(settings, np.arange(n), np.zeros((n, 2), np.uint32), np.zeros((n, 1)), ev)
    run.thresholds = list(thresholds)
    return settings, run


def test_seeds_at_ties_drawn_uniformly():
    """5 samples below b and 45 tied at b = 1 (the 10th smallest): the 10 seeds are drawn uniformly
    from the 50 with score <= b, so each low sample is a seed with probability 10/50 (not always, as
    the 10 lowest would make it); distinct, at most b, reproducible. Without ties: the 10 lowest."""
    settings, run = _level0([0.5] * 5 + [1.0] * 45 + [2.0] * 50)
    low = []
    for repeat in range(400):
        lv = subset._Level(settings, repeat, run, 1.0)
        roots = lv.root[0]
        assert len(set(roots.tolist())) == 10 and np.all(run.score[roots] <= 1.0)
        low.append(np.sum(roots < 5))
    assert 0.17 < np.mean(low) / 5 < 0.23  # 2000 draws of p = 0.2: s.e. 0.009
    np.testing.assert_array_equal(subset._Level(settings, 3, run, 1.0).root[0],
                                  subset._Level(settings, 3, run, 1.0).root[0])
    settings, run = _level0(np.arange(100.0)[::-1])
    np.testing.assert_array_equal(subset._Level(settings, 0, run, 9.0).root[0], np.arange(99, 89, -1))


@pytest.mark.parametrize("tied, stalled", [(91, True), (90, False)])
def test_stall_needs_n_minus_ns_plus_one_tied(tied, stalled):
    """N = 100, Ns = 10, every sample at most the last threshold 1: the repeat stalls exactly when
    at least N - Ns + 1 = 91 samples tie at it (the 10th smallest is then 1)."""
    settings, run = _level0([0.5] * (100 - tied) + [1.0] * tied, thresholds=[1.0])
    level = subset._plan(settings, 0, run)
    assert (level is None) == stalled and run.stop == ("stalled" if stalled else "")


class _Tied:
    """Every sample scores 1: the first threshold keeps them all, the next cannot move."""

    dim = 2

    def keys(self, ids):
        return np.zeros((len(ids), 2), np.uint32)

    def evaluate(self, keys, z):
        n = len(z)
        return subset.Evaluation(np.ones(n), np.ones(n, np.int64), np.zeros(n, np.int32))


def test_ties_share_and_stall():
    settings = subset.SubsetSettings(particles=20, quantile=0.1, repeats=2)
    combined, reps = subset.estimate(_Tied(), settings)
    for r in reps:
        assert r["stop"] == "stalled" and r["shares"] == [1.0] and r["p_hat"] == 0.0
    assert combined["p_hat"] == 0.0 and combined["p_high"] == combined["stalled_reach"] == 1.0


def test_asym_high_none_where_a_repeat_has_no_bound():
    """A repeat whose last share is 0 has an infinite c.o.v.: with the mean above 0 the asymptotic
    interval has no high end (None: null in JSON, not Infinity)."""
    import json

    settings = subset.SubsetSettings(particles=100, repeats=2)
    reps = [dict(p_hat=p, rel_var=v, levels=1, env_steps=1, resim_env_steps=1, stop="event", accept=[0.3],
                 rho=[0.9], reach_upper95=1.0, free=[0.0], distinct=[100], roots=[100, 10], saved_env_steps=0)
            for p, v in ((2e-3, 0.1), (0.0, math.inf))]
    combined = subset.combine(reps, settings)
    assert combined["asym_low"] == 0.0 and combined["asym_high"] is None
    assert "Infinity" not in json.dumps(combined)


def test_certain_event_stops_at_once():
    combined, (rep,) = subset.estimate(subset.GaussianTail([1.0], -1.0), subset.SubsetSettings(
        particles=100, repeats=1))
    assert rep["levels"] == 0 and rep["stop"] == "event" and rep["env_steps"] == 100
    assert combined["p_hat"] == rep["final_share"] > 0.7


@pytest.mark.parametrize("argv, word", [
    (["--method", "mcmc"], "method"), (["--method", "subset", "--particles", "15"], "integer >= 1"),
    (["--method", "subset", "--quantile", "1.5"], "quantile"), (["--accept", "0.3"], "only with method"),
    (["--method", "subset", "--accept", "0"], "accept"), (["--moves", "local"], "only with method"),
    (["--method", "subset", "--moves", "later"], "moves"), (["--key-moves", "0.1"], "key_moves: only"),
    (["--latent-layout"], "latent_layout: only"),
    (["--method", "subset", "--latent-noise", "x"], "latent_noise"),
    (["--method", "subset", "--key-moves", "1"], "key_moves"),
    (["--first", "1000"], "first: only"), (["--method", "subset", "--first", "10"], "first"),
    (["--others", "inf"], "others: only"), (["--method", "subset", "--others", "drop"], "others: must be"),
    (["--method", "subset", "--max-levels", "3", "--floor", "1e-7"], "cannot reach"),
])
def test_cli_refuses(argv, word, tmp_path, capsys):
    from jaxherd import cli

    assert cli.main(["rare", "paper", "--out", str(tmp_path / "r"), *argv]) == 2
    err = capsys.readouterr().err
    assert word in err and err.count("\n") == 1
    assert not (tmp_path / "r").exists()


def test_cli_refuses_the_random_worlds_layout_in_z(tmp_path, capsys):
    from jaxherd import cli

    out = tmp_path / "r"
    argv = ["rare", "random", "--method", "subset", "--latent-layout", "--out", str(out)]
    argv += [arg for w in ("vertex", "otp", "dash", "goal") for arg in ("--set", f"w_{w}=0")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "latent_layout: only the paper world" in err and err.count("\n") == 1 and not out.exists()


def test_rare_settings_method():
    """``[sweep] rare = {method = "subset", ...}``: its settings checked as subset simulation's; an ams
    table's canonical form (the spec hash's part) is the one from before the method existed."""
    from jaxherd.splitting.run import RareSettings

    sub = RareSettings.from_table({"method": "subset", "particles": 1000, "accept": 0.3})
    assert sub.estimator(4) == subset.SubsetSettings(particles=1000, accept=0.3, max_levels=2000, seed=4)
    assert sub.canonical()["method"] == "subset"
    assert set(RareSettings().canonical()) == {"event", "particles", "quantile", "repeats", "max_levels",
                                               "floor", "stop_below", "mc_episodes", "score"}
    with pytest.raises(ConfigError, match="quantile: particles"):
        RareSettings.from_table({"method": "subset", "particles": 15})
    local = RareSettings.from_table({"method": "subset", "particles": 1000, "moves": "local"})
    assert local.estimator().moves == "local" and local.canonical()["moves"] == "local"
    assert "moves" not in sub.canonical()  # global: the hash from before local moves
    latent = RareSettings.from_table({"method": "subset", "particles": 1000, "key_moves": 0.1,
                                      "latent_noise": "normal", "latent_layout": True})
    assert latent.estimator().key_moves == 0.1
    assert {"key_moves", "latent_noise", "latent_layout"} <= set(latent.canonical())
    assert not {"key_moves", "latent_noise", "latent_layout"} & set(sub.canonical())
    config = latent.latent_config(Config())
    assert (config.latent_noise_law, config.latent_layout) == ("normal", True)
    assert RareSettings().latent_config(Config()) == Config()
    first = RareSettings.from_table({"method": "subset", "particles": 1000, "first": 20_000})
    assert first.estimator().level0 == 20_000 and first.canonical()["first"] == 20_000
    assert "first" not in sub.canonical() and sub.estimator().level0 == 1000
    for key, value in (("key_moves", 0.1), ("latent_noise", "normal"), ("latent_layout", True),
                       ("first", 2000), ("others", "inf")):
        with pytest.raises(ConfigError, match=f"{key}: only with method = 'subset'"):
            RareSettings.from_table({key: value})
    with pytest.raises(ConfigError, match="latent_noise: must be one of"):
        RareSettings.from_table({"method": "subset", "latent_noise": "gauss"})


@pytest.mark.slow  # compiles the latent episodes (test_latent.py's config and lanes: shared in a worker)
def test_rare_by_subset_on_latent_episodes(tmp_path):
    """``jaxherd.rare(..., method="subset")``: a cell's stratum by subset simulation over
    LatentEpisodes, one level, its progress per level, failing samples with their z, and a rerun
    on the same directory reads every repeat back (the same summary)."""
    import json

    import jaxherd
    from jaxherd.types import Config

    config = Config(dt=0.2, horizon=400, latent_draws=30, noise=True)
    lines = []
    kwargs = dict(config=config, method="subset", particles=20, quantile=0.5, repeats=2, max_levels=1,
                  floor=0.6, lanes=8, seed=1, out=tmp_path, beacon_speed=1.0, sense_sigma=0.01)
    report = jaxherd.rare("paper", "breach", progress=lines.append, **kwargs)
    (row,) = report.strata
    assert row["method"] == "subset" and row["levels"] == 1.0 and set(row["stops"]) <= {"event", "max_levels"}
    assert 0 < report.summary["p_hat"] <= 0.5 and report.summary["p_low"] <= report.summary["p_hat"]
    assert any(line.startswith("paper: repeat 1 level 1: b = ") for line in lines)
    assert report.run["method"] == "subset" and report.failures
    assert all(len(f["z"]) == 114 and f["score"] <= 0 for f in report.failures)  # 30 + 4 + 80 noise blocks
    first = json.loads((tmp_path / "summary.json").read_text())
    lines.clear()
    again = jaxherd.rare("paper", "breach", progress=lines.append, **kwargs)
    assert not lines and again.summary == report.summary
    assert json.loads((tmp_path / "summary.json").read_text()) == first


def test_checkpoint_from_before_local_moves_resumes(tail, tmp_path):
    """A checkpoint without what local moves added (each sample's env-steps, first_use, closest, the
    per-level free, moved and distinct) resumes with global moves to the bits of an unbroken repeat."""
    import pickle

    settings = subset.SubsetSettings(particles=100, quantile=0.1, repeats=1, seed=5)
    unbroken = subset.run_repeat(tail, settings, 0)
    path = tmp_path / "repeat.pkl"
    two_levels = dataclasses.replace(settings, max_levels=2, floor=0.5)
    subset.run_repeat(tail, two_levels, 0, path)
    run = pickle.loads(path.read_bytes())
    run.stop = ""
    for name in ("steps", "first_use", "closest", "free", "moved", "distinct", "saved_env_steps", "lineage",
                 "lineages"):
        delattr(run, name)
    path.write_bytes(pickle.dumps(run))
    resumed = subset.run_repeat(tail, settings, 0, path)
    assert resumed["levels"] == unbroken["levels"] == 3
    assert resumed["lineages"] == [] and len(unbroken["lineages"]) == 4
    assert (resumed["p_hat"], resumed["thresholds"]) == (unbroken["p_hat"], unbroken["thresholds"])


def test_a_larger_level0_is_its_n0_samples_drawn_n_at_a_time():
    """first = N0 > N: level 0 draws the N0 samples of one stream N at a time (the same z as one
    draw of N0 rows) and keys of root ids repeat * N0 + i, keeps only those at or below the Ns-th
    lowest score (every one that can seed level 1) and every score; its share is Ns / N0 with the
    binomial delta^2 of N0 samples, and the level's seeds are the Ns lowest of all N0."""
    toy = subset.GaussianTail(A, T)
    settings = subset.SubsetSettings(particles=20, quantile=0.1, first=130, seed=3)
    (run,) = subset._level0(toy, settings, [2], [None], [None])
    z = np.random.default_rng([3, 2, 0]).standard_normal((130, toy.dim))
    ids = 2 * 130 + np.arange(130)
    every = toy.evaluate(toy.keys(ids), z).score
    np.testing.assert_array_equal(run.plain, every)
    low = np.argsort(every)[:2]
    np.testing.assert_array_equal(np.sort(run.root), np.sort(ids[low]))
    np.testing.assert_array_equal(run.z[np.argsort(run.score)], z[low])
    assert run.env_steps == 130 and run.roots == [130] and len(run.lengths) == 2
    level = subset._plan(settings, 2, run)
    assert level.threshold == np.sort(every)[1]
    assert run.shares == [2 / 130] and run.delta2 == [pytest.approx((1 - 2 / 130) / 2)]
    assert subset._plain_hits(run) == [2]
    np.testing.assert_array_equal(np.sort(level.root[0]), np.sort(ids[low]))


class _Rare(subset.GaussianTail):
    """The event ``z0 + z1 >= 4 sqrt 2`` (p = Phi(-4) = 3.17e-5), except for the keys of one root id
    in five thousand (``id % 5000 == 4999``), whose event is ``z0 + z1 >= 0`` (1/2): p = 0.9998 *
    3.17e-5 + 1e-4 = 1.32e-4, most of it in a mode no pCN move reaches (the key stays along a
    chain)."""

    def __init__(self):
        super().__init__([1.0, 1.0], 4.0 * math.sqrt(2.0), seed=7)

    def evaluate(self, keys, z):
        ev = super().evaluate(keys, z)
        special = np.asarray(keys)[:, 1] % 5000 == 4999
        return ev._replace(score=np.where(special, ev.score - self.t, ev.score))


def test_a_mode_of_the_key_is_missed_by_n_and_found_by_first():
    """Level 0 of N = 500 (root ids below 2000 in 4 repeats) never meets the rare keys' mode: the
    repeats reach the event and report the ordinary tail, 3.2e-5, whose interval misses p =
    1.3e-4; with first = 20,000 (four rare keys a repeat) the seeds hold the mode and the 4
    repeats' interval covers p (and the ordinary tail lies below its low end)."""
    from scipy import stats

    toy, ordinary = _Rare(), float(stats.norm.sf(4.0))
    p = 0.9998 * ordinary + 1e-4
    small, _ = subset.estimate(toy, subset.SubsetSettings(particles=500, quantile=0.1, repeats=4, seed=1))
    big, reps = subset.estimate(toy, subset.SubsetSettings(particles=500, quantile=0.1, repeats=4, seed=1,
                                                           first=20_000))
    assert small["stops"] == ["event"] and small["p_high"] < p
    assert big["stops"] == ["event"] and ordinary < big["p_low"] <= p <= big["p_high"]
    assert all(r["plain"] == 20_000 and r["shares"][0] == 50 / 20_000 for r in reps)


def test_a_repeat_below_what_level_0_saw_is_refuted():
    """A repeat whose 95 % bound of reaching a threshold is below the low end of the Wilson 99.9 %
    interval of level 0's share there stops as refuted before running the level: no "below", and
    its reach_upper95 is that share's Wilson 95 % high end (the event lies below the threshold)."""
    from jaxherd.stats import wilson_interval

    toy = subset.GaussianTail(A, T)
    settings = subset.SubsetSettings(particles=100, quantile=0.1, stop_below=1e-12)
    ids = np.arange(100)
    keys, z = toy.keys(ids), np.random.default_rng(0).standard_normal((100, toy.dim))
    run = subset._start(settings, ids, keys, z, toy.evaluate(keys, z))
    run.shares, run.delta2, run.thresholds = [1e-6], [0.01], [np.inf]  # as if a level had said 1e-6
    assert subset._plan(settings, 0, run) is None and run.stop == "refuted"
    assert subset._plain_hits(run) == [100, 10]  # the faked threshold inf holds all 100
    rep = subset._result(run, settings)
    assert rep["reach_upper95"] == float(wilson_interval(10, 100)[1]) > 0.1
    combined = subset.combine([rep, rep], settings)
    assert not combined["below"] and combined["p_high"] >= rep["reach_upper95"]
    run = subset._start(settings, ids, keys, z, toy.evaluate(keys, z))
    run.shares, run.delta2, run.thresholds = [0.5], [0.01], [np.inf]  # within what level 0 saw
    assert subset._plan(settings, 0, run) is not None and run.stop == ""


def test_level0_resumes_part_way_with_the_same_bits(tail, tmp_path):
    """first > N: after each of level 0's batches the repeat's checkpoint holds its part-way state,
    so a run killed between two batches resumes from the next one and gives the uninterrupted
    run's bits (the z stream's state is saved with it)."""
    settings = subset.SubsetSettings(particles=100, quantile=0.1, repeats=2, first=500, seed=6)
    whole, _ = subset.estimate(tail, settings)

    class Killed(subset.GaussianTail):
        calls = 0

        def evaluate(self, keys, z):
            Killed.calls += 1
            if Killed.calls == 3:
                raise KeyboardInterrupt
            return super().evaluate(keys, z)

    with pytest.raises(KeyboardInterrupt):
        subset.estimate(Killed(A, T), settings, out=tmp_path)
    (start,) = {type(r) for r in subset.load_runs([tmp_path / "repeat0000.pkl", tmp_path / "repeat0001.pkl"])}
    assert start is subset._Start
    resumed, _ = subset.estimate(tail, settings, out=tmp_path)
    assert resumed == whole


def test_near_cut_density_by_hand():
    """local_near's q(tau | z) for t* = 9: half uniform on 0..9 (0.05 each), half on floor(0.9 * 9) = 8
    .. 9 (0.25 each); 0 past t*; a law (it sums to 1) for every t*."""
    tau = np.array([0, 3, 7, 8, 9, 10])
    np.testing.assert_allclose(subset._near_density(tau, np.full(6, 9)), [0.05, 0.05, 0.05, 0.3, 0.3, 0.0])
    for reach in (0, 1, 2, 9, 10, 1749):
        total = subset._near_density(np.arange(reach + 2), np.full(reach + 2, reach)).sum()
        assert total == pytest.approx(1.0)


def test_a_repeat_below_what_another_repeats_level_0_saw_is_refuted_for_the_cell():
    """combine checks every repeat against all the repeats' level 0s pooled: a repeat whose own level 0
    has nothing below its threshold but another's has 30 of 100 there (its 95 % bound 1e-6 under the
    pooled Wilson 95 % low end) is refuted for the cell: no "below", p_high at least the pooled
    share's Wilson 95 % high end; the other repeat, within it, is not."""
    from jaxherd.stats import wilson_interval

    toy = subset.GaussianTail(A, T)
    settings = subset.SubsetSettings(particles=100, quantile=0.1, repeats=2, stop_below=1e-12)
    ids = np.arange(100)
    keys, z = toy.keys(ids), np.random.default_rng(0).standard_normal((100, toy.dim))
    runs = [subset._start(settings, ids, keys, z, toy.evaluate(keys, z)) for _ in range(2)]
    b = float(runs[0].plain.min()) - 1.0  # below all of repeat 0's own level 0
    runs[1].plain = runs[1].plain - (np.sort(runs[1].plain)[29] - b)  # 30 of repeat 1's at or below b
    for run, share in zip(runs, (1e-6, 0.5), strict=True):
        run.shares, run.delta2, run.thresholds, run.stop = [share], [0.01], [b], "below"
    reps = [subset._result(run, settings) for run in runs]
    combined = subset.combine(reps, settings)
    assert combined["refuted_pooled"] == [0] and not combined["below"]
    assert combined["p_high"] >= float(wilson_interval(30, 200)[1]) > 0.1
    assert subset.combine([reps[0], reps[0]], settings)["refuted_pooled"] == []  # its own level 0 alone
