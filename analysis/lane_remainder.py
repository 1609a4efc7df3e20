"""Does an episode's result depend on the lane it ran in? (docs/sweeps.md, "Lanes".)

    python analysis/lane_remainder.py --lanes 50 --episodes 400

Runs episodes ``0 .. episodes - 1`` of the paper cell (1 x the bound, dt 0.05 s, 200 s, sensing
noise of 0.01 m) through :func:`jaxherd.batch.run_batch` twice, the second time in another order
(so each episode in another lane), and prints how many episodes differ in each summary field.
"""

import argparse

import numpy as np

from jaxherd import batch, scenarios
from jaxherd.types import Config


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--lanes", type=int, default=50)
    ap.add_argument("--episodes", type=int, default=400)
    args = ap.parse_args()
    config = Config(dt=0.05, horizon=4000, noise=True)
    params = scenarios.Scenario.resolve("paper", dict(beacon_speed=1.0, sense_sigma=0.01), config.dt).params()
    config = batch.run_config(config, "paper", params.weights, False)
    n = args.episodes
    keys = batch.episode_keys(5, 0, np.arange(n))
    perm = np.random.default_rng(0).permutation(n)
    runs = [batch.run_batch(k, config, batch.broadcast_params(params, n), "paper", lanes=args.lanes)
            for k in (keys, keys[perm])]
    for field in runs[0]._fields:
        first, second = np.asarray(getattr(runs[0], field))[perm], np.asarray(getattr(runs[1], field))
        print(f"{args.lanes} lanes, {field}: {int(np.sum(first != second))} of {n} differ")


if __name__ == "__main__":
    main()
