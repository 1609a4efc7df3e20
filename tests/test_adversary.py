"""The worst-case attacker search: gradients, counterexamples, agreement of the methods."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from jaxherd import adversary, plots, scenarios, stats, sweep
from jaxherd.adversary.rollout import _escort_start
from jaxherd.batch import episode_key
from jaxherd.cli import main
from jaxherd.spec import SpecError, parse_spec
from jaxherd.types import BREACH, CONTACT, ESCORT, RUNNING, Config, make_params
from jaxherd.validate import ConfigError

CONFIG = Config()
KEY = episode_key(0, 0, 0)
# A design made weak on purpose: the beacons at three times the Theorem-3 bound (at twice the
# bound, judged in continuous time, this budget finds no breach).
WEAK = dict(beacon_speed=3.0)
# One budget for the search and its random twin: 64 x 50 rollouts of 10 s.
SEARCH = dict(restarts=64, steps=50, segments=16, window=200)
SEARCH_FLAGS = ["--restarts", "64", "--steps", "50", "--segments", "16", "--window", "200"]


@pytest.fixture(scope="module")
def starts():
    """The formed formation of episode (0, 0, 0), paper design and weak design (one compile)."""
    out = {}
    for name, over in (("paper", {}), ("weak", WEAK)):
        params = scenarios.scenario_params("paper", **over)
        out[name] = params, _escort_start("paper", KEY, CONFIG, params)
    return out


@pytest.fixture(scope="module")
def searches(starts):
    """CEM and random headings on the weak design, CEM with the evading attacker on the paper
    design, all with the same budget."""
    out = {}
    for method, design, evade in (("cem", "weak", False), ("random", "weak", False), ("cem", "paper", True)):
        params, start = starts[design]
        acfg = adversary.AttackConfig(method=method, evade=evade, **SEARCH)
        found = adversary.search(KEY, start, CONFIG, params, acfg, jax.random.key(0))
        replayed = adversary.replay_attack(found.theta, KEY, start, CONFIG, params, acfg)[0]
        out[method, design] = found, replayed
    return out


@pytest.mark.slow
def test_escort_start_is_the_formed_formation(starts):
    for _, start in starts.values():
        assert int(start.stage) == ESCORT and bool(start.alive)
        assert 50 < int(start.step) < 400 and int(start.esc_steps) == 1


def _float64(tree):
    return jax.tree.map(lambda x: x.astype(jnp.float64) if jnp.issubdtype(x.dtype, jnp.floating) else x, tree)


@pytest.mark.slow
def test_surrogate_gradient_matches_finite_differences(starts):
    acfg = adversary.AttackConfig(segments=3, window=30)
    with jax.enable_x64(True):
        params = make_params(dtype=jnp.float64)
        start = _float64(starts["paper"][1])
        assert start.x_A.dtype == jnp.float64, "float64 is not enabled"

        def surrogate(theta):
            r = adversary.attack_rollout(theta, KEY, start, CONFIG, params, acfg)[0]
            return r.surrogate, r

        f = jax.jit(jax.value_and_grad(surrogate, has_aux=True))  # one compile for values and gradient
        theta = jnp.asarray([0.3, 2.0, 4.0])
        (value, r), grad = f(theta)
        assert int(r.outcome) == RUNNING  # no event inside the window: the surrogate is smooth here
        assert np.all(np.isfinite(grad)) and np.abs(grad).max() > 1e-3
        h = 1e-6
        fd = [(f(theta.at[i].add(h))[0][0] - f(theta.at[i].add(-h))[0][0]) / (2 * h) for i in range(3)]
        np.testing.assert_allclose(grad, fd, rtol=1e-4, atol=1e-7)
        # the soft-min lies below the exact minimum, by at most tau log(count)
        assert value <= r.margin + 1e-12
        assert r.margin - value <= acfg.temperature * np.log(acfg.window * 3) + 1e-9


@pytest.mark.slow
def test_search_finds_a_breach_on_the_weak_design_deeper_than_random_headings(searches):
    found, replayed = searches["cem", "weak"]
    assert int(replayed.outcome) == BREACH  # the counterexample replays in the real step
    assert float(replayed.margin) < 0 and int(found.breaches) >= 1
    # The same budget of uniform headings: CEM's worst breach is deeper by more than 1 cm.
    rand, _ = searches["random", "weak"]
    assert float(found.rollout.margin) < float(rand.rollout.margin) - 0.01, (
        float(found.rollout.margin), float(rand.rollout.margin))


def test_search_finds_no_breach_on_the_paper_design(searches):
    # The risk-averse attacker of Section V (evasion within R_e) with searched headings; it keeps a
    # positive margin. (Without evasion, the larger searches of docs/adversary.md end in contact, not breach.)
    found, replayed = searches["cem", "paper"]
    assert int(found.breaches) == 0 and int(replayed.outcome) != BREACH
    assert float(replayed.margin) > 0
    np.testing.assert_allclose(float(found.rollout.margin), float(replayed.margin), rtol=1e-5)
    history = np.asarray(found.history)
    assert np.all(np.diff(history) <= 0) and history[-1] == pytest.approx(float(found.rollout.margin))


@pytest.mark.slow
def test_adam_optimises_and_agrees_with_cem_on_a_single_heading(starts):
    # One heading for half a second: a smooth one-dimensional problem whose margin has three local
    # minima over the heading (0.4409 m at 5.236 rad, 0.1348 m at pi, 0.09117 m at 1.047 rad, from
    # a 721-point grid) and is a bowl of about 0.3 m/rad^2 around the lowest. Adam's 8 starts of
    # search key 6 are all outside that basin's bottom: the best of them has a margin of 0.224 m.
    params, start = starts["paper"]
    out = {}
    for method, restarts, steps, seed in (("adam", 8, 30, 6), ("cem", 16, 15, 1)):
        acfg = adversary.AttackConfig(method=method, restarts=restarts, steps=steps, segments=1, window=10)
        out[method] = adversary.search(KEY, start, CONFIG, params, acfg, jax.random.key(seed))
    adam, cem = out["adam"], out["cem"]
    assert int(adam.rollout.outcome) == int(cem.rollout.outcome) == RUNNING
    history = np.asarray(adam.history)  # best so far; step 0 evaluates the starts themselves
    assert np.all(np.diff(history) <= 0) and history[-1] == float(adam.rollout.margin)
    assert history[0] > 0.2  # the best start
    assert history[0] - history[-1] > 0.1  # the updates descend to the bottom of the bowl
    # The same minimum as CEM's, to 2e-5 m (0.008 rad in the bowl); both just above 0.0911 m.
    assert float(adam.rollout.margin) == pytest.approx(float(cem.rollout.margin), abs=2e-5)
    assert 0.0911 < float(cem.rollout.margin) < 0.0913
    gap = (float(adam.theta[0]) - float(cem.theta[0]) + np.pi) % (2 * np.pi) - np.pi
    assert abs(gap) < 0.01


@pytest.mark.slow
def test_new_float_settings_reuse_the_compiled_search(starts):
    # The float fields are traced: the single-heading search above, with another learning rate and
    # another surrogate, runs in the program compiled once for it.
    params, start = starts["paper"]
    base = adversary.AttackConfig(method="adam", restarts=8, steps=30, segments=1, window=10)
    first = adversary.search(KEY, start, CONFIG, params, base, jax.random.key(6))
    compiled = adversary.search._cache_size()
    slower = adversary.search(KEY, start, CONFIG, params, dataclasses.replace(base, learning_rate=0.05),
                              jax.random.key(6))
    smoother = dataclasses.replace(base, temperature=0.2, clearance=0.5, contact_weight=2.0)
    replayed = adversary.replay_attack(first.theta, KEY, start, CONFIG, params, base)[0]
    replays = adversary.replay_attack._cache_size()
    again = adversary.replay_attack(first.theta, KEY, start, CONFIG, params, smoother)[0]
    assert adversary.search._cache_size() == compiled
    assert adversary.replay_attack._cache_size() == replays
    # ... and the new values are used: another descent, another surrogate of the same attack.
    assert float(slower.history[-1]) != float(first.history[-1])
    assert float(again.surrogate) != float(replayed.surrogate)
    assert float(again.margin) == float(replayed.margin)  # the exact margin does not depend on them


def test_no_escort_is_a_result_and_a_bad_window_an_error(starts, monkeypatch):
    from jaxherd.adversary import worst_case

    params, start = starts["paper"]
    acfg = adversary.AttackConfig(segments=1, window=10)

    def never(*args):
        raise AssertionError("the capture ran")

    monkeypatch.setattr(worst_case, "_escort_start", never)
    with pytest.raises(ValueError,
                       match=r"^window: 10 periods must end before the episode horizon 10 ") as err:
        adversary.attack_design("paper", params, acfg, Config(horizon=10))
    assert not isinstance(err.value, adversary.NoEscort)
    late = r"\[sweep\] adversary.window: 400 periods must end before the episode horizon 300"
    with pytest.raises(SpecError, match=late):
        parse_spec({"sweep": {"episodes_per_cell": 1, "horizon": 300, "adversary": {"method": "cem"}}})

    ended = start._replace(alive=jnp.asarray(False), outcome=jnp.asarray(CONTACT, jnp.int32))
    monkeypatch.setattr(worst_case, "_escort_start", lambda *args: ended)
    with pytest.raises(adversary.NoEscort, match=r"ended in contact before its escort started"):
        adversary.attack_design("paper", params, acfg, CONFIG)
    monkeypatch.setattr(worst_case, "_escort_start", lambda *args: start)
    short = Config(horizon=int(start.step) + 10)  # the window fits the horizon, not after this capture
    with pytest.raises(ValueError, match=rf"^horizon: capture took {int(start.step)} periods") as err:
        adversary.attack_design("paper", params, acfg, short)
    assert not isinstance(err.value, adversary.NoEscort)


def test_attack_config_checks():
    for bad in (dict(method="sgd"), dict(restarts=0), dict(objective="x"), dict(temperature=0.0),
                dict(method="cem", restarts=1), dict(evade=1)):
        with pytest.raises(ValueError):
            adversary.AttackConfig(**bad)


@pytest.mark.slow
def test_cli_attack_saves_a_replayable_attack(tmp_path, capsys, searches):
    args = ["attack", "--method", "cem", *SEARCH_FLAGS, "--set", "beacon_speed=3.0", "--out", str(tmp_path)]
    assert main([*args, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    found, replayed = searches["cem", "weak"]  # the same search: the same compiled program and numbers
    assert out["breach_found"] and out["outcome"] == "breach"
    assert out["worst_margin"] == pytest.approx(float(replayed.margin), rel=1e-6)
    res, config = adversary.load_attack(tmp_path / "attack.json")
    assert res.summary["outcome_name"] == "breach"
    assert res.summary["worst_margin"] == pytest.approx(out["worst_margin"], rel=1e-5)
    alive = np.asarray(res.frames.alive)
    assert alive[:20].all() and not alive[-1]  # capture, then the attack up to its breach
    assert main(["attack", "--method", "bfgs"]) == 2


@pytest.mark.slow
def test_sweep_adversary_columns(tmp_path, searches):
    raw = {"sweep": {"episodes_per_cell": 1, "adversary": {"method": "cem", **SEARCH}},
           "axes": {"beacon_speed": [3.0]}}
    spec = parse_spec(raw)
    assert spec.adversary == adversary.AttackConfig(method="cem", **SEARCH)
    assert spec.hash != parse_spec({"sweep": {"episodes_per_cell": 1}, "axes": raw["axes"]}).hash
    plan = sweep.plan_sweep(spec)
    table = sweep.adversary_columns(plan, plan.cells, tmp_path)
    assert bool(table["breach_found"][0]) and table["worst_case_held"][0] == 0.0
    assert table["worst_margin"][0] < 0 and table["attack_outcome"][0] == "breach"
    again = sweep.adversary_columns(plan, plan.cells, tmp_path)  # resumed from the cell files
    pd.testing.assert_frame_equal(table, again)
    for bad in ({"method": "sgd"}, {"restart": 3}, 5):
        with pytest.raises(SpecError, match="adversary"):
            parse_spec({"sweep": {"episodes_per_cell": 1, "adversary": bad}})


def test_sweep_records_no_escort_and_raises_a_bad_setting(tmp_path, starts, monkeypatch):
    from jaxherd.adversary import worst_case

    _, start = starts["paper"]
    spec = parse_spec({"sweep": {"episodes_per_cell": 1, "horizon": int(start.step) + 10,
                                 "adversary": {"method": "cem", "restarts": 2, "steps": 1, "segments": 1,
                                               "window": 15}}})
    plan = sweep.plan_sweep(spec)
    monkeypatch.setattr(worst_case, "_escort_start", lambda *args: start)  # the window ends too late
    with pytest.raises(ConfigError, match=r"^horizon: capture took"):
        sweep.adversary_columns(plan, plan.cells, tmp_path / "late")
    assert not list((tmp_path / "late").glob("cell-*.json"))  # an error is not saved as a result
    ended = start._replace(alive=jnp.asarray(False), outcome=jnp.asarray(CONTACT, jnp.int32))
    monkeypatch.setattr(worst_case, "_escort_start", lambda *args: ended)
    table = sweep.adversary_columns(plan, plan.cells, tmp_path / "ended")
    assert table["attack_outcome"][0].startswith("no escort: the episode")
    assert len(list((tmp_path / "ended").glob("cell-*.json"))) == 1


def test_heatmap_of_worst_case_columns(tmp_path):
    cells = pd.DataFrame({"alpha_hat": [0.55, 0.55, 0.8, 0.8], "beacon_speed": [1.0, 3.0, 1.0, 3.0],
                          "n": 10, "successes": 10, "breach_found": [False, True, False, True],
                          "worst_min_J": [0.01, -0.2, 0.02, -0.1], "worst_margin": [0.02, -0.1, 0.01, -0.3]})
    cells["worst_case_held"] = 1.0 - cells["breach_found"]
    for metric in ("worst_case_held", "worst_margin"):
        fig = plots.heatmap(cells, "alpha_hat", "beacon_speed", metric=metric, out=tmp_path / f"{metric}.png")
        assert (tmp_path / f"{metric}.png").stat().st_size > 0
        fig.clf()
    pooled = stats.aggregate_cells(cells, ["beacon_speed"])
    np.testing.assert_allclose(pooled["worst_case_held"], [1.0, 0.0])
    np.testing.assert_allclose(pooled["worst_margin"], [0.01, -0.3])
