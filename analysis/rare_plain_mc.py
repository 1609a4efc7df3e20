"""Plain Monte-Carlo beside splitting (docs/rare.md): a cell's outcome counts over many episodes.

    python analysis/rare_plain_mc.py --episodes 1000000 --out runs/rare_mc.json \
        --dt 0.1 --set beacon_speed=1.975 --set K_p=1.25
    python analysis/rare_plain_mc.py ... --noise --set sense_sigma=0.01   # sensing noise (docs/model.md)

Episodes run in chunks of ``--chunk`` through :func:`jaxherd.batch.run_cell`
(episode keys ``(seed, cell, e)``); the counts so far are rewritten after
every chunk, so a stopped run leaves what it finished.
"""

import argparse
import json
import time

import numpy as np

from jaxherd import batch, scenarios
from jaxherd.types import OUTCOMES, Config


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--episodes", type=int, default=1_000_000)
    ap.add_argument("--chunk", type=int, default=16384)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--dt", type=float, default=0.05)
    ap.add_argument("--horizon", type=int, default=None, help="default: 200 s")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--noise", action="store_true", help="sensing noise (Config.noise; --set sense_sigma=S)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    overrides = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    config = Config(dt=args.dt, horizon=args.horizon or int(round(200 / args.dt)), noise=args.noise)
    resolved = scenarios.Scenario.resolve(args.scenario, overrides, args.dt, config)
    counts, steps, done, start = np.zeros(len(OUTCOMES), np.int64), 0, 0, time.time()
    while done < args.episodes:
        n = min(args.chunk, args.episodes - done)
        out = batch.run_cell(resolved.name, config, resolved.params(), n, seed=args.seed,
                             cell=done // args.chunk, chunk=n)
        counts += np.bincount(out["outcome"], minlength=len(OUTCOMES))
        steps += int(out["steps"].sum())
        done += n
        tally = dict(zip(OUTCOMES, counts.tolist(), strict=True))
        with open(args.out, "w") as f:
            json.dump(dict(scenario=args.scenario, overrides=overrides, dt=args.dt, horizon=config.horizon,
                           noise=args.noise,
                           seed=args.seed, chunk=args.chunk, episodes=done, env_steps=steps,
                           wall_s=round(time.time() - start, 1), counts=tally),
                      f, indent=1)
        print(done, tally, f"{time.time() - start:.0f} s", flush=True)


if __name__ == "__main__":
    main()
