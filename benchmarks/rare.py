"""Splitting's cost per decade of probability (docs/rare.md): env-steps and wall time.

    python benchmarks/rare.py --out benchmarks/rare_results.json
    python benchmarks/rare.py --method subset --particles 1000 --out benchmarks/rare_subset_results.json

The rows are the random walk of :mod:`jaxherd.splitting.toy` (T = 200, a
level ``a`` per decade, exact probability known) through the estimator the
episodes use: for each, ``--repeats`` repeats of ``--particles`` particles
killing ``--quantile`` per level, with the levels, env-steps and wall time
of one repeat, the relative error of the mean of the repeats, and plain
Monte-Carlo's env-steps for the same relative error, ``T (1 - p) / (p e^2)``.
Compilation is done before the clock starts.

``--method subset``: subset simulation (:mod:`jaxherd.splitting.subset`) on the
Gaussian tail ``P(a . z >= t) = Phi(-t)`` (``|a| = 1``, ``dim 4``), one ``t`` per
decade 1e-1 .. 1e-9, ``--particles`` samples a level keeping ``--quantile``; a
sample is one evaluation (one env-step on the toy; an episode's periods on
episodes), so plain Monte-Carlo's is ``(1 - p) / (p e^2)``. The rows also give
the mean over the exact value (the estimator's O(1/N) bias), how the repeats stopped and the
fewest distinct root samples any level of a repeat came from.
"""

import argparse
import json
import math
import time

import numpy as np

from jaxherd.splitting import ams, subset, toy

T = 200
LEVELS = (24, 38, 48, 56, 64, 70, 76, 82)  # exact probabilities 9.0e-2 .. 4.4e-9, one per decade


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--quantile", type=float, default=0.1)
    ap.add_argument("--method", choices=("ams", "subset"), default="ams")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    if args.method == "subset":
        return subset_rows(args)
    warm = ams.AMSSettings(particles=args.particles, repeats=1)
    ams.estimate(toy.RandomWalk(T, LEVELS[0]), warm)  # compile
    rows = []
    for a in LEVELS:
        p = toy.exact(T, a)
        settings = ams.AMSSettings(particles=args.particles, quantile=args.quantile, repeats=args.repeats,
                                   seed=a)
        start = time.perf_counter()
        combined, reps = ams.estimate(toy.RandomWalk(T, a, seed=a), settings)
        wall = time.perf_counter() - start
        est = np.array([r["p_hat"] for r in reps])
        rel_err = float(est.std(ddof=1) / math.sqrt(len(est)) / p)
        steps = combined["env_steps"]
        rows.append(dict(a=a, exact=p, p_hat=combined["p_hat"], rel_err=rel_err, levels=combined["levels"],
                         env_steps_per_repeat=steps / args.repeats, wall_s_per_repeat=wall / args.repeats,
                         mc_env_steps_same_error=T * (1 - p) / (p * rel_err**2), splitting_env_steps=steps))
        print(json.dumps(rows[-1]), flush=True)
    with open(args.out, "w") as f:
        json.dump(dict(settings=vars(args), T=T, rows=rows), f, indent=1)


def subset_rows(args):
    from scipy import stats

    a = (0.6, 0.8, 0.0, 0.0)
    rows = []
    for decade in range(1, 10):
        t = float(stats.norm.isf(10.0**-decade))
        p = subset.exact_tail(a, t)
        settings = subset.SubsetSettings(particles=args.particles, quantile=args.quantile,
                                         repeats=args.repeats, seed=decade)
        start = time.perf_counter()
        combined, reps = subset.estimate(subset.GaussianTail(a, t), settings)
        wall = time.perf_counter() - start
        est = np.array([r["p_hat"] for r in reps])
        rel_err = float(est.std(ddof=1) / math.sqrt(len(est)) / p)
        steps = combined["env_steps"]
        stops = sorted({r["stop"] for r in reps})
        rows.append(dict(t=t, exact=p, p_hat=combined["p_hat"], mean_over_exact=combined["p_hat"] / p,
                         rel_err=rel_err, levels=combined["levels"],
                         env_steps_per_repeat=steps / args.repeats, wall_s_per_repeat=wall / args.repeats,
                         mc_env_steps_same_error=(1 - p) / (p * rel_err**2), subset_env_steps=steps,
                         stops={k: sum(r["stop"] == k for r in reps) for k in stops},
                         least_roots=min(min(r["roots"]) for r in reps)))
        print(json.dumps(rows[-1]), flush=True)
    with open(args.out, "w") as f:
        json.dump(dict(settings=vars(args), a=a, rows=rows), f, indent=1)


if __name__ == "__main__":
    main()
