"""How many heading segments the episodes of a cell draw (docs/rare.md, "Episodes as functions
of z"): what ``episodes.LATENT_DRAWS`` must cover.

    python analysis/rare_latent_draws.py --dt 0.05 --episodes 256 --noise --set sense_sigma=0.01 \
        --speeds 1 1.5 2 3 [--scenario random --set w_vertex=0 ...] [--score judgment]

For each beacon speed (x the Theorem-3 bound) and each stratum z moves, runs
``--episodes`` samples of :class:`jaxherd.splitting.episodes.LatentEpisodes`
(root keys, z standard normal) and prints the segments drawn (``State.att_count``:
its largest, 99th percentile and mean), the outcomes, the score's spread and
the period of each score's minimum after the escort began (median).
"""

import argparse
import json
import time

import numpy as np

from jaxherd import scenarios
from jaxherd.splitting import episodes
from jaxherd.types import OUTCOMES, Config


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--dt", type=float, default=0.05)
    ap.add_argument("--episodes", type=int, default=256)
    ap.add_argument("--speeds", type=float, nargs="+", default=[1.0, 1.5, 2.0, 3.0])
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--noise", action="store_true")
    ap.add_argument("--score", default="judgment")
    ap.add_argument("--lanes", type=int, default=64)
    args = ap.parse_args()
    fixed = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    config = Config(dt=args.dt, horizon=int(round(200 / args.dt)), noise=args.noise)
    for speed in args.speeds:
        overrides = {**fixed, "beacon_speed": speed}
        resolved = scenarios.Scenario.resolve(args.scenario, overrides, args.dt, config)
        params = resolved.params()
        for stratum in episodes.latent_strata(params):
            if stratum.method != "subset":
                continue
            start = time.time()
            sp = episodes.stratum_params(params, stratum.strategy)
            system = episodes.LatentEpisodes(resolved.name, config, sp, "breach", lanes=args.lanes,
                                             score=args.score)
            keys = system.keys(np.arange(args.episodes))
            z = np.random.default_rng(1).standard_normal((args.episodes, system.dim))
            ext = system.run(keys, z)
            count = np.asarray(ext.final.att_count)
            score = ext.path.min(axis=1)
            after = ext.path.argmin(axis=1) - np.asarray(ext.final.capture_time) / args.dt
            outcomes = np.bincount(np.asarray(ext.final.outcome), minlength=len(OUTCOMES))
            print(f"{resolved.name} dt {args.dt} speed {speed} {stratum.strategy}: segments max "
                  f"{count.max()}, p99 {np.percentile(count, 99):.0f}, mean {count.mean():.1f} (z holds "
                  f"{system.draws // 3}); "
                  f"{dict((o, int(c)) for o, c in zip(OUTCOMES, outcomes, strict=True) if c)}; "
                  f"score min {score.min():.3f} median {np.median(score):.3f}; its period after the escort "
                  f"began: median {np.median(after):.0f}; {time.time() - start:.0f} s", flush=True)


if __name__ == "__main__":
    main()
