"""The fingerprint of the program ``run_batch`` compiles for the paper scenario's default config
(SHA-256 of its lowered StableHLO): run it in two checkouts, and equal digests mean the same
program, so the same cost, whatever the machine's load (docs/rare.md, "Episodes as functions of z").

    python benchmarks/same_program.py
"""

import hashlib

import numpy as np

from jaxherd import batch, scenarios
from jaxherd.types import Config


def main():
    config = Config()
    params = scenarios.Scenario.resolve("paper", {}, config.dt).params()
    config = batch.run_config(config, "paper", params.weights)
    keys = batch.episode_keys(0, 0, np.arange(64))
    lowered = batch.run_batch.lower(keys, config, batch.broadcast_params(params, 64), "paper", lanes=64)
    text = lowered.as_text()
    print(hashlib.sha256(text.encode()).hexdigest(), f"{len(text):,} characters")


if __name__ == "__main__":
    main()
