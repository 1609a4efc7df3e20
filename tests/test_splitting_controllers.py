"""Splitting with other controllers than the dual-stage one: breach reads the containment set a
controller declares (its Report), and is refused for one that declares none; the other events
work with any controller."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxherd import cli, scenarios
from jaxherd.controllers import Report
from jaxherd.splitting import episodes, run
from jaxherd.types import CONTACT, Config
from jaxherd.validate import ConfigError


def test_set_inner_distance_reads_the_report():
    """A unit square's set about (1, 0) moving at (2, 0) m/s, dt 0.5 s: half-way through the
    period its centre is at (1.5, 0)."""
    offsets = jnp.array([[1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0]])
    normals = jnp.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    report = Report(set_centre=jnp.array([1.0, 0.0]), set_offsets=offsets, set_normals=normals,
                    set_velocity=jnp.array([2.0, 0.0]))
    config = Config(dt=0.5)
    for x_A, frac, want in (([1.8, 0.2], 0.5, 0.7), ([2.9, 0.0], 0.5, -0.4), ([1.8, 0.2], 0.0, 0.2),
                            ([2.1, 0.95], 1.0, 0.05)):
        got = episodes.set_inner_distance(jnp.array(x_A), report, jnp.asarray(frac), config)
        np.testing.assert_allclose(got, want, atol=1e-6)


def test_breach_needs_a_declared_set(tmp_path, capsys):
    """pursuit declares no set: breach refused in one line (exit 2), nothing written; the other
    events, and breach with formation_only (which declares one), are accepted."""
    with pytest.raises(ConfigError, match="declares none"):
        episodes.check_event("breach", Config(controller="pursuit"))
    for event in ("intrusion", "collision", "contact"):
        episodes.check_event(event, Config(controller="pursuit"))
    params = scenarios.Scenario.resolve("paper").params()
    run.rare_cell("paper", Config(controller="formation_only"), params, "breach")
    assert cli.main(["rare", "paper", "--controller", "pursuit", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "containment set" in err and err.count("\n") == 1
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_contact_splits_with_pursuit():
    """Episodes of a controller without act_escort (one queue, the whole step): the running
    contact score is <= 0 exactly where an episode ended by contact."""
    lanes = 4
    config = Config(dt=0.2, horizon=300, controller="pursuit")
    params = scenarios.Scenario.resolve("paper", {"beacon_speed": 3.0}, 0.2, config).params()
    system = episodes.Episodes("paper", config, params, "contact", seed=1, lanes=lanes)
    states, keys = system.roots(np.arange(lanes))
    ext = system.extend(states, keys, np.zeros(lanes, np.int32), keys)
    outcome = ext.final.outcome
    np.testing.assert_array_equal(ext.path.min(axis=1) <= 0, outcome == CONTACT)
    np.testing.assert_array_equal(ext.steps, ext.final.step)
    assert np.any(outcome == CONTACT)
