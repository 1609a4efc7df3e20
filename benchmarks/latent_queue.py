"""Subset simulation's episodes: ``LatentEpisodes.run``'s chunks against ``evaluate``'s queue (docs/rare.md).

    python benchmarks/latent_queue.py --lanes 48 --samples 1000 --rounds 2

The samples of the curve's cell (the paper scenario at ``--beacon-speed`` times the bound, dt
0.05 s, 200 s, sensing noise of 0.01 m, the judgment score of a breach, every period's noise and
the layout in z) run to their ends twice a round, alternated: by :meth:`LatentEpisodes.run`
(chunks of ``--lanes`` lanes, each chunk until its longest episode ends) and by
:meth:`LatentEpisodes.queued` (what ``evaluate`` runs: a lane takes the next sample as its episode
ends). Prints each one's wall time and env-steps per second and how many samples the two gave
another score, closest period, length or outcome (the two put a sample in other lanes: none where
``--lanes`` is a multiple of the CPU's vector width). Compilation is done before the clock starts.
"""

import argparse
import time

import numpy as np

from jaxherd import scenarios
from jaxherd.splitting import episodes
from jaxherd.types import Config


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--lanes", type=int, default=48)
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--beacon-speed", type=float, default=1.0)
    args = ap.parse_args()
    config = Config(dt=0.05, horizon=4000, noise=True, latent_noise_law="normal", latent_layout=True)
    params = scenarios.Scenario.resolve("paper", dict(beacon_speed=args.beacon_speed, sense_sigma=0.01),
                                        config.dt).params()
    system = episodes.LatentEpisodes("paper", config, params, "breach", seed=9, lanes=args.lanes,
                                     score="judgment")
    keys = system.keys(np.arange(args.samples))
    z = np.random.default_rng(0).standard_normal((args.samples, system.dim))
    system.run(keys[:1], z[:1])
    system.queued(keys[:1], z[:1])
    for r in range(args.rounds):
        t = time.perf_counter()
        ext = system.run(keys, z)
        chunks = time.perf_counter() - t
        t = time.perf_counter()
        queued = system.queued(keys, z)
        queue = time.perf_counter() - t
        steps = int(np.sum(queued.steps))
        chunked = (ext.path.min(axis=1), ext.path.argmin(axis=1), ext.steps, ext.final.outcome)
        differ = np.zeros(args.samples, bool)
        for a, b in zip((queued.score, queued.closest, queued.steps, queued.outcome), chunked, strict=True):
            differ |= a != b
        print(f"round {r}: {args.samples} samples, {steps} env-steps, {args.lanes} lanes: run's chunks "
              f"{chunks:.1f} s ({steps / chunks:,.0f} env-steps/s), the queue {queue:.1f} s "
              f"({steps / queue:,.0f}), {chunks / queue:.2f}x; samples whose bits differ: "
              f"{int(differ.sum())}", flush=True)


if __name__ == "__main__":
    main()
