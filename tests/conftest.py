"""Shared fixtures: compiled functions are built once per session and shape."""

import os

import numpy as np
import pytest

from jaxherd import batch, executors
from jaxherd.types import Config, make_params

PAPER = Config()

# The breach-heavy cell (coarse dt, beacons at 3 x the bound) of tests/test_splitting.py's
# `breachy` fixture, which tests/test_latent.py's hash-step test and tests/test_rare_sweep.py's
# spec run too, so that they share its programs (one lane count, one config).
BREACHY = dict(beacon_speed=3.0)
BREACHY_DT = 0.2
BREACHY_CONFIG = Config(dt=BREACHY_DT, horizon=400)
BREACHY_LANES = 16
BREACHY_SEED = 1


@pytest.fixture(scope="session", autouse=True)
def compilation_cache(tmp_path_factory):
    """One persistent compilation cache for this run: the tests' own process, the other
    pytest-xdist workers and the CLI subprocesses (the console script's
    :func:`jaxherd.executors.use_compilation_cache`) load a program another of them has
    compiled instead of compiling it again. A temporary directory of this run (the
    workers' common base), so no test reads or fills the user's cache; an executable
    loaded from it is the one the compiler would build, so no bits change."""
    base = tmp_path_factory.getbasetemp()
    cache = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "jax-cache"
    cache.mkdir(exist_ok=True)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(executors.CACHE_ENV, str(cache))
        executors.use_compilation_cache(str(cache))
        yield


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


SLOW_FIXTURES = {
    "conftest": {"batch256"},
    "test_adaptive": {"runs"},
    "test_adversary": {"starts", "searches"},
    "test_attackers": {"recorded"},
    "test_plots": {"episode"},
    "test_ray": {"local"},
    "test_reference": {"start_states", "random_before_escort"},
    "test_scenarios_path": {"episode"},
    "test_sweep": {"base"},
    "test_worlds": {"sampled"},
}
"""Session fixtures that compile or run a large program, by the module that defines them:
every test that uses one is in the slow tier (``-m slow``), since the first of them pays for it."""


HEAVY_FIRST = ("test_sim", "test_sweep", "test_ray", "test_splitting", "test_rare_sweep", "test_compare",
               "test_latent", "test_subset", "test_controllers", "test_worlds", "test_adversary",
               "test_mismatch")
"""The modules collected first, in this order (the order of the tests within a module stays as
written): in one process ``test_sweep``'s ``base`` fixture then counts its compiles before
``test_ray`` and ``test_adaptive`` compile the same programs. (Chosen as the longest modules, for
``--dist loadfile`` to hand them out first; pytest-xdist 3.8 and later hand out the modules with
the most tests first instead, and honouring this order measured slower: docs/testing.md.)"""


def pytest_collection_modifyitems(items):
    """Mark ``slow`` every test that uses a fixture of :data:`SLOW_FIXTURES`; put the modules of
    :data:`HEAVY_FIRST` first."""
    for item in items:
        slow = SLOW_FIXTURES["conftest"] | SLOW_FIXTURES.get(item.module.__name__, set())
        if slow & set(item.fixturenames):
            item.add_marker(pytest.mark.slow)
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.module.__name__, len(rank)))
