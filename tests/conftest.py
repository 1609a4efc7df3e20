"""Shared fixtures: compiled functions are built once per session and shape."""

import numpy as np
import pytest

from jaxherd import batch
from jaxherd.types import Config, make_params

PAPER = Config()


@pytest.fixture(scope="session")
def paper_config():
    return PAPER


@pytest.fixture(scope="session")
def paper_params():
    return make_params()


def keys_for(n, seed=0, cell=0):
    """Sweep-style keys for episodes 0..n-1 of one cell."""
    return batch.episode_keys(seed, cell, np.arange(n))


@pytest.fixture(scope="session")
def batch256():
    """Summaries of 256 randomised paper episodes for each controller."""
    keys = keys_for(256, seed=7)
    out = {}
    for controller in ("corrected", "printed"):
        cfg = Config(controller=controller)
        out[controller] = batch.run_batch(keys, cfg, batch.broadcast_params(make_params(), 256))
    return out
