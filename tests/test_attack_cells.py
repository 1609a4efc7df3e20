"""The vmapped search over a group's cells agrees with the per-cell search."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxherd import adversary, scenarios
from jaxherd.types import Config

ACFG = adversary.AttackConfig(method="cem", restarts=4, steps=2, segments=2, window=20)


def _stacked(*designs):
    params = [scenarios.scenario_params("paper", **d) for d in designs]
    return params, type(params[0])(*(jnp.stack(leaves) for leaves in zip(*params, strict=True)))


@pytest.mark.slow
def test_attack_cells_gives_the_per_cell_verdicts_and_masks_a_cell_without_escort():
    config = Config(horizon=600)
    (p0, p1), both = _stacked(dict(beacon_speed=1.0), dict(beacon_speed=3.0))
    grouped = adversary.attack_cells("paper", both, [0, 1], ACFG, config)
    for cell, params, got in zip((0, 1), (p0, p1), grouped, strict=True):
        want = adversary.attack_design("paper", params, ACFG, config, 0, cell).summary
        for key in ("breach_found", "outcome", "escort_start_step", "breach_rollouts"):
            assert got.summary[key] == want[key], key
        np.testing.assert_allclose(got.summary["worst_margin"], want["worst_margin"], atol=1e-5)
        assert got.summary["cell"] == cell
    # A horizon the capture cannot finish in: every lane is masked and reported as no escort.
    short = adversary.attack_cells("paper", both, [0, 1], ACFG, Config(horizon=40))
    assert all(isinstance(r, adversary.NoEscort) and "before its escort started" in str(r) for r in short)
