"""Subset simulation (jaxherd.splitting.subset): the estimator on a Gaussian tail with an exact
answer, its settings, ties, the Au-Beck c.o.v., checkpoints and bits."""

import math

import numpy as np
import pytest

from jaxherd.splitting import subset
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
    (dict(max_levels=3, floor=1e-7), "cannot reach"),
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
        assert all(c >= settings.quantile for c in r["shares"])  # no ties: exactly p0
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


def test_coverage(tail):
    """Over 50 independent estimates of 4 repeats (N = 1000, p0 = 0.1), the t interval covers the exact
    1e-6 about as often as its nominal 95 % (at least 85 %), and the mean of all 200 repeats is within
    3 standard errors of it, give or take the estimator's O(1 / N) bias (+11 % at this N over 1000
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
    settings = subset.SubsetSettings(particles=200, quantile=0.1, repeats=2, stop_below=1e-3)
    combined, reps = subset.estimate(tail, settings)
    assert combined["below"] and all(r["stop"] == "below" for r in reps)
    for r in reps:
        assert r["reach_upper95"] < 1e-3
        assert r["delta2"][0] == pytest.approx(0.9 / (200 * 0.1))  # level 0 is i.i.d.: gamma = 0
        bound = math.exp(sum(math.log(c) for c in r["shares"]) + 1.645 * math.sqrt(sum(r["delta2"])))
        assert r["reach_upper95"] == pytest.approx(bound, rel=1e-12)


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


def test_certain_event_stops_at_once():
    combined, (rep,) = subset.estimate(subset.GaussianTail([1.0], -1.0), subset.SubsetSettings(
        particles=100, repeats=1))
    assert rep["levels"] == 0 and rep["stop"] == "event" and rep["env_steps"] == 100
    assert combined["p_hat"] == rep["final_share"] > 0.7


@pytest.mark.parametrize("argv, word", [
    (["--method", "mcmc"], "method"), (["--method", "subset", "--particles", "15"], "integer >= 1"),
    (["--method", "subset", "--quantile", "1.5"], "quantile"), (["--accept", "0.3"], "only with method"),
    (["--method", "subset", "--accept", "0"], "accept"),
    (["--method", "subset", "--max-levels", "3", "--floor", "1e-7"], "cannot reach"),
])
def test_cli_refuses(argv, word, tmp_path, capsys):
    from jaxherd import cli

    assert cli.main(["rare", "paper", "--out", str(tmp_path / "r"), *argv]) == 2
    err = capsys.readouterr().err
    assert word in err and err.count("\n") == 1
    assert not (tmp_path / "r").exists()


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


@pytest.mark.slow  # compiles the latent episodes (test_latent.py's config and lanes: shared in a worker)
def test_rare_by_subset_on_latent_episodes(tmp_path):
    """``jaxherd.rare(..., method="subset")``: a cell's stratum by subset simulation over
    LatentEpisodes, one level, its progress per level, failing samples with their z, and a rerun
    on the same directory reads every repeat back (the same summary)."""
    import json

    import jaxherd
    from jaxherd.types import Config

    config = Config(dt=0.2, horizon=400, latent_draws=30)
    lines = []
    kwargs = dict(config=config, method="subset", particles=20, quantile=0.5, repeats=2, max_levels=1,
                  floor=0.6, lanes=8, seed=1, out=tmp_path, beacon_speed=1.0)
    report = jaxherd.rare("paper", "breach", progress=lines.append, **kwargs)
    (row,) = report.strata
    assert row["method"] == "subset" and row["levels"] == 1.0 and set(row["stops"]) <= {"event", "max_levels"}
    assert 0 < report.summary["p_hat"] <= 0.5 and report.summary["p_low"] <= report.summary["p_hat"]
    assert any(line.startswith("paper: repeat 1 level 1: b = ") for line in lines)
    assert report.run["method"] == "subset" and report.failures
    assert all(len(f["z"]) == 34 and f["score"] <= 0 for f in report.failures)  # 30 segment draws + 4
    first = json.loads((tmp_path / "summary.json").read_text())
    lines.clear()
    again = jaxherd.rare("paper", "breach", progress=lines.append, **kwargs)
    assert not lines and again.summary == report.summary
    assert json.loads((tmp_path / "summary.json").read_text()) == first
