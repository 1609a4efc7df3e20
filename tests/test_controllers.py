"""The controller protocol and registry (jaxherd.controllers): registration, refusals by
abstract evaluation, and what the world does for a controller that declares nothing."""

import hashlib
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from jaxherd import cli, controllers, sim
from jaxherd.controllers import Controller, Report, dual_stage
from jaxherd.sweep import run_sweep
from jaxherd.types import RUNNING, SUCCESS, Config, make_params

EXAMPLES = str(Path(__file__).resolve().parents[1] / "examples")


@pytest.fixture
def examples_path(monkeypatch):
    monkeypatch.syspath_prepend(EXAMPLES)


def _init(key, obs, params, config):
    return jnp.zeros((), jnp.int32)


def _still(key, obs, cstate, params, config):
    """Defenders stand still; counts its periods."""
    return jnp.zeros_like(obs.x_D), cstate + 1, Report()


STILL = Controller(name="still", init=_init, act=_still)


def test_registry_refuses_a_duplicate_name_and_accepts_the_same_object_again():
    controllers.register(STILL)
    assert controllers.register(STILL) is STILL  # a module imported twice
    other = Controller(name="still", init=_init, act=_still)
    with pytest.raises(ValueError, match="'still' is already registered"):
        controllers.register(other)
    assert controllers.get("still") is STILL and "still" in controllers.names()
    with pytest.raises(ValueError, match="reserved"):
        controllers.register(other, name="corrected")


def test_aliases_and_refusals_by_name():
    assert controllers.get("corrected") is controllers.get("printed") is dual_stage.DUAL_STAGE
    assert controllers.names()[0] == "dual_stage"
    with pytest.raises(ValueError, match="unknown controller 'nope'"):
        controllers.get("nope")
    with pytest.raises(ValueError, match="cannot import 'no_such_module'"):
        controllers.get("no_such_module:X")
    with pytest.raises(ValueError, match="unknown controller"):
        Config(controller="nope")
    with pytest.raises(ValueError, match="declares unknown report part"):
        Controller(name="x", init=_init, act=_still, declares=frozenset({"fence"}))


def test_an_import_path_is_imported_and_registered(examples_path):
    c = controllers.get("ring_herder:RING_HERDER")
    assert c.name == "ring_herder" and c.source == "ring_herder:RING_HERDER"
    assert controllers.get("ring_herder:RING_HERDER") is c
    assert "ring_herder" in sys.modules
    with pytest.raises(ValueError, match="is not a jaxherd.controllers.Controller"):
        controllers.get("ring_herder:init")


def _params(controller):
    return sim.controller_params(controller, make_params(), jnp.float32)


@pytest.mark.parametrize("act, message", [
    (lambda k, o, c, p, cfg: (jnp.zeros(3), c, Report()), r"u_D of \(3,\) float32, expected \(3, 2\) float32"
     ),
    (lambda k, o, c, p, cfg: (jnp.zeros((3, 2), jnp.int32), c, Report()), r"u_D of \(3, 2\) int32"),
    (lambda k, o, c, p, cfg: (o.x_D, c.astype(jnp.float32), Report()), "a state unlike init's"),
    (lambda k, o, c, p, cfg: (o.x_D, c, (1, 2)), r"must return \(u_D, cstate, Report\)"),
    (lambda k, o, c, p, cfg: (o.x_D, c, Report(J=o.x_D[:, 0])), "has J but does not declare 'J'"),
    (lambda k, o, c, p, cfg: (o.x_D, c, Report(escorting=o.x_A[0] > 0)),
     "has escorting but does not declare 'phase'"),
    (lambda k, o, c, p, cfg: (o.x_D @ o.x_A[:1], c, Report()), "act fails on abstract inputs"),
])
def test_wrong_act_shapes_are_refused_in_one_line(act, message):
    bad = Controller(name="bad", init=_init, act=act)
    with pytest.raises(ValueError, match=message) as err:
        controllers.check_controller(bad, Config(), _params(bad))
    assert "controller 'bad'" in str(err.value) and "\n" not in str(err.value)


def test_a_declared_part_must_be_reported():
    phased = Controller(name="phased", init=_init, act=_still, declares=frozenset({"phase"}))
    with pytest.raises(ValueError, match=r"report.escorting is nothing, expected \(\) bool"):
        controllers.check_controller(phased, Config(), _params(phased))


def test_the_dual_stage_controller_and_the_example_pass_the_check(examples_path):
    for name in ("dual_stage", "ring_herder:RING_HERDER"):
        c = controllers.get(name)
        controllers.check_controller(c, Config(controller=name), _params(c))


@jax.jit
def _judge_without_set(x_A0, x_A1):
    x_D = jnp.array([[10.0, 10.0], [-10.0, 10.0], [0.0, -10.0]])
    areas = (jnp.array([-50.0, 0.0]), jnp.asarray(3.0), jnp.array([2.0, 0.0]), jnp.asarray(1.0))
    state = sim.initial_state(x_A0, x_D, sim.world.obstacles(jnp.array([[100.0, 100.0]]), jnp.array([1.0]),
                                                              jnp.array([True])),
                              Config(M=1), make_params(), areas=areas)
    return sim._judge(state, Config(M=1), make_params(), (x_A0, x_D), (x_A1, x_D), state.centres_next,
                      jnp.asarray(False), None, (jnp.zeros(2), jnp.zeros_like(x_D)), success_always=True)


@pytest.mark.slow
def test_without_a_set_or_phase_arrival_counts_and_nothing_is_a_breach():
    # Into the safe area (centre (2, 0), radius 1) from (0, 0) to (1.5, 0): entry at s = 2/3.
    outcome, s_end, judged = _judge_without_set(jnp.zeros(2), jnp.array([1.5, 0.0]))
    assert int(outcome) == SUCCESS and float(s_end) == pytest.approx(2 / 3, abs=1e-6)
    assert not bool(judged.breached)
    outcome, _, judged = _judge_without_set(jnp.zeros(2), jnp.array([-0.5, 0.0]))
    assert int(outcome) == RUNNING and not bool(judged.breached)


def test_surrounded_and_the_defender_ring():
    x_D = jnp.array([[1.0, 0.0], [-1.0, 1.0], [-1.0, -1.0]])
    inside, outside, (vertices, guards) = jax.jit(lambda x_D: (
        sim.surrounded(jnp.zeros(2), x_D), sim.surrounded(jnp.array([2.0, 0.0]), x_D),
        sim.defender_ring(jnp.zeros(2), x_D)))(x_D)
    assert bool(inside) and not bool(outside)
    # Bearings: defender 2 (-135 deg), 0 (0 deg), 1 (135 deg): orders 0, 1, 2 are defenders 2, 0, 1.
    np.testing.assert_array_equal(np.asarray(guards), [1, 2, 0])
    np.testing.assert_allclose(np.asarray(vertices), [[-1.0, 0.0], [0.0, -0.5], [0.0, 0.5]])


@pytest.mark.parametrize("name, message", [("nope", "unknown controller 'nope'"),
                                           ("no_such_module:X", "cannot import 'no_such_module'")])
def test_the_cli_refuses_a_bad_controller_in_one_line(name, message, capsys):
    assert cli.main(["run", "--controller", name]) == 2
    err = capsys.readouterr().err
    assert err.startswith("jaxherd: error: ") and err.count("\n") == 1 and message in err


def test_a_controller_sees_its_own_parameters_by_their_short_names(examples_path):
    ring = controllers.get("ring_herder:RING_HERDER")
    ctrl = {"ring_herder.ring": jnp.float32(3.0), "other.ring": jnp.float32(9.0)}
    given = make_params()._replace(ctrl=ctrl)
    seen = sim.controller_params(ring, given, jnp.float32).ctrl
    assert set(seen) == {"ring", "gain"} and float(seen["ring"]) == 3.0 and float(seen["gain"]) == 2.0


FLAT_MODULE = """
import jax.numpy as jnp
from jaxherd.controllers import Controller, Report
def init(key, obs, params, config):
    return ()
def act(key, obs, cstate, params, config):
    return jnp.zeros(obs.x_D.shape[0]), cstate, Report()
FLAT = Controller(name="flat", init=init, act=act)
"""


def _spec(tmp_path, names, extra="", sweep=""):
    path = tmp_path / "spec.toml"
    path.write_text(f'[sweep]\nname = "t"\nepisodes_per_cell = 4\nscenario = "paper"\nhorizon = 60\n{sweep}\n'
                    f'[axes]\ncontroller = {json.dumps(names)}\n{extra}')
    return path


@pytest.mark.parametrize("names, extra, message", [
    (["flat_mod:FLAT"], "", r"controller 'flat': act returns u_D of (3,) float32, expected (3, 2) float32"),
    (["dual_stage", "nope"], "", "unknown controller 'nope'"),
    (["gone_mod:X"], "", "cannot import 'gone_mod'"),
    (["ring_herder:RING_HERDER"], '"ring_herder.nope" = [1.0]', "unknown parameter 'ring_herder.nope'"),
    (["ring_herder:RING_HERDER"], '"ring_herder.ring" = ["wide"]', "ring_herder.ring: must be a finite"),
    (["arc_drive"], '"arc_drive.radius" = [0.4, -1.0]', "arc_drive.radius: must be in (0, inf), got -1.0"),
])
def test_a_sweep_refuses_a_bad_controller_before_anything_runs(names, extra, message, tmp_path, monkeypatch,
                                                                capsys, examples_path):
    (tmp_path / "flat_mod.py").write_text(FLAT_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "out"
    assert cli.main(["sweep", str(_spec(tmp_path, names, extra)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert not out.exists()


@pytest.mark.slow
def test_a_user_controller_in_a_sweep_beside_dual_stage_and_two_baselines(tmp_path, examples_path, capsys):
    """Done-when 1 of issue 22: the import-path controller, dual_stage, pursuit and arc_drive in one
    sweep (from Python), paired with dual_stage in the cells table, and the difference heatmap (from
    the command line). 40 s episodes: the arc drive herds some of them, pursuit runs into the attacker
    (test_baselines' hand values and invariants check its law; this its run through the step)."""
    names = ["dual_stage", "ring_herder:RING_HERDER", "pursuit", "arc_drive"]
    spec = _spec(tmp_path, names, "V_A = [0.9]\n", 'compare = "dual_stage"\nlanes = 4\n')
    spec.write_text(spec.read_text().replace("horizon = 60", "horizon = 800"))
    report = run_sweep(spec, tmp_path / "out")
    cells = report.table.set_index("controller")
    assert list(cells.index) == names and report.compiles == 4
    assert np.isnan(cells.loc["ring_herder:RING_HERDER", "breach_rate"])
    assert cells.loc["dual_stage", "breach_rate"] == 0.0
    assert (cells["key_cell"] == 0).all()  # all four meet the same episodes
    assert (cells["compare_cell"] == 0).all() and np.isnan(cells.loc["dual_stage", "diff_ci_low"])
    episodes = pd.read_parquet(tmp_path / "out" / "episodes").sort_values(["cell", "episode"])
    won = {c: episodes.loc[episodes["controller"] == c, "success"].to_numpy(bool) for c in names}
    # The user's controller in run_batch: no J, no PC events, and the ring closes round the
    # attacker within 140 periods (7 s; all four at 6.15 s here): the escort stage began when it did.
    ring = episodes[episodes["controller"] == "ring_herder:RING_HERDER"]
    assert ring["min_J"].isna().all() and (ring["pc_events"] == 0).all()
    assert (ring["capture_time"] < 7.0).all() and (ring["escort_time"] > 0).all()
    for name in names[1:]:  # the paired columns, counted again from the episodes
        row = cells.loc[name]
        assert row["n10"] == (won[name] & ~won["dual_stage"]).sum()
        assert row["n01"] == (~won[name] & won["dual_stage"]).sum()
        assert row["success_diff"] == pytest.approx((row["n10"] - row["n01"]) / 4)
        assert row["diff_ci_low"] <= row["success_diff"] <= row["diff_ci_high"]
    assert cells.loc["arc_drive", "n10"] > 0
    # Pursuit through the step: it runs into the attacker at full speed before surrounding it.
    chase = episodes[episodes["controller"] == "pursuit"]
    assert (chase["outcome"] == "contact").all() and (chase["escort_time"] == 0).all()
    np.testing.assert_allclose(chase["peak_speed"], make_params().V_D, rtol=1e-6)
    np.testing.assert_allclose(chase["min_gap"], make_params().agent_radius, rtol=1e-5)
    fenced = episodes["controller"] == "dual_stage"  # the one that declares a containment set
    assert episodes.loc[~fenced, "breaches"].isna().all() and (episodes.loc[fenced, "breaches"] == 0).all()
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["controllers"]["ring_herder:RING_HERDER"]["sha256"] == hashlib.sha256(
        (Path(EXAMPLES) / "ring_herder.py").read_bytes()).hexdigest()
    figure = tmp_path / "diff.png"
    assert cli.main(["heatmap", str(tmp_path / "out"), "--x", "V_A", "--y", "controller",
                     "--diff-from", "dual_stage", "--out", str(figure)]) == 0
    assert capsys.readouterr().out == f"{figure}\n" and figure.stat().st_size > 0


def test_a_controllers_ranges_are_checked_at_their_ends():
    """``Controller.ranges``: an open end refuses the end itself, a closed end allows it, and a
    range that does not hold the parameter's default is refused when the controller is built."""
    from jaxherd import validate
    from jaxherd.validate import ConfigError

    validate.check_value("arc_drive.half_angle", 3.141592653589793)  # [0, pi]: pi allowed
    validate.check_value("arc_drive.avoid_gain", 0.0)  # [0, inf)
    validate.check_value("arc_drive.radius", 1e-9)
    for name, value in (("arc_drive.radius", 0.0), ("arc_drive.half_angle", 3.2),
                        ("formation_only.gain", 0.0), ("formation_only.standoff", -0.1)):
        with pytest.raises(ConfigError, match=f"{name}: must be in"):
            validate.check_value(name, value)
    with pytest.raises(ValueError, match="must be .lo, hi, lo_in, hi_in. of one of its parameters"):
        Controller(name="bad_range", init=lambda *a: (), act=lambda *a: None, params={"g": -1.0},
                   ranges={"g": (0.0, 1.0, True, True)})
