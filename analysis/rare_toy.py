"""Splitting against an exact answer (docs/rare.md): the random walk of
:mod:`jaxherd.splitting.toy` through the estimator the episodes use.

    python analysis/rare_toy.py --experiments 20 --out runs/rare_toy.json

For each (T, a): ``experiments`` independent estimates of ``repeats`` repeats
each; the table gives the exact probability, the mean of every repeat and
its standard error, how often each 95 % interval covered the exact value,
the levels and env-steps of a repeat, and the env-steps ratio of plain
Monte-Carlo to splitting at equal relative error.
"""

import argparse
import json
import math
import time

import numpy as np

from jaxherd.splitting import ams, toy

CASES = ((60, 18), (100, 40), (200, 80))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--experiments", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--quantile", type=float, default=0.1)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    rows = []
    for T, a in CASES:
        start = time.time()
        p = toy.exact(T, a)
        cover_t = cover_asym = 0
        estimates, steps, levels = [], [], []
        for e in range(args.experiments):
            system = toy.RandomWalk(T, a, seed=1000 * e + 7)  # roots of their own in every experiment
            settings = ams.AMSSettings(particles=args.particles, quantile=args.quantile, repeats=args.repeats,
                                       seed=1000 * e + 7)
            combined, reps = ams.estimate(system, settings)
            cover_t += combined["p_low"] <= p <= combined["p_high"]
            cover_asym += combined["asym_low"] <= p <= combined["asym_high"]
            estimates += [r["p_hat"] for r in reps]
            steps += [r["env_steps"] for r in reps]
            levels += [r["levels"] for r in reps]
        est = np.array(estimates)
        rel_var = float(est.var(ddof=1) / p**2)
        # Plain Monte-Carlo: T env-steps per walk and relative variance (1 - p) / p per walk.
        ratio = (T * (1 - p) / p) / (float(np.mean(steps)) * rel_var)
        stderr = float(est.std(ddof=1) / math.sqrt(len(est)))
        rows.append(dict(T=T, a=a, exact=p, mean=float(est.mean()), stderr=stderr,
                         cover_t=cover_t / args.experiments, cover_asym=cover_asym / args.experiments,
                         levels=float(np.mean(levels)), env_steps=float(np.mean(steps)), rel_var=rel_var,
                         mc_ratio=ratio, repeats=len(est), wall_s=round(time.time() - start, 1)))
        print(json.dumps(rows[-1]), flush=True)
    with open(args.out, "w") as f:
        json.dump(dict(settings=vars(args), rows=rows), f, indent=1)


if __name__ == "__main__":
    main()
