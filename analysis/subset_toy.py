"""Subset simulation on the Gaussian tail P(a . z >= t) = 1e-6 (docs/rare.md, "Subset simulation").

For each N (samples per level): E independent estimates of R repeats each, through
jaxherd.splitting.subset as the episodes run; prints and writes (--out) the mean of all
repeats over the exact value, how often the t interval (and the asymptotic Au-Beck one) of an
estimate covers it (an asym_high of None, no bound, covers above asym_low), the repeats' spread
against the mean Au-Beck c.o.v., the acceptance rates, the bias the order statistics of an
i.i.d. level predict ((Ns / (Ns - 1)) per level), how the repeats stopped, and each level's
distinct root samples (least, median, repeats that reached it).

    PYTHONPATH=$PWD python analysis/subset_toy.py --samples 100 500 1000 2000 --estimates 100 \
        --repeats 10 --out runs/subset_toy.json
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from jaxherd.splitting import subset

A = (0.6, 0.8, 0.0, 0.0)  # |a| = 1: two directions do not matter
T = 4.753424  # Phi(-T) = 1.0000e-6


def roots_per_level(res: list[dict]) -> list[list]:
    """Per level (0, 1, ...): the least and the median count of distinct root samples over the
    repeats that reached it, and how many repeats reached it."""
    out = []
    for k in range(max(len(r["roots"]) for r in res)):
        at = np.array([r["roots"][k] for r in res if len(r["roots"]) > k])
        out.append([int(at.min()), float(np.median(at)), len(at)])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, nargs="+", default=[100, 500, 1000, 2000])
    ap.add_argument("--quantile", type=float, default=0.1)
    ap.add_argument("--estimates", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--out")
    args = ap.parse_args()
    system = subset.GaussianTail(A, T)
    p = subset.exact_tail(A, T)
    rows = []
    for n in args.samples:
        settings = subset.SubsetSettings(particles=n, quantile=args.quantile, repeats=args.repeats,
                                         seed=args.seed)
        t0 = time.perf_counter()
        res = subset.run_repeats(system, settings, range(args.estimates * args.repeats))
        wall = time.perf_counter() - t0
        est = [subset.combine(res[e * args.repeats:(e + 1) * args.repeats], settings)
               for e in range(args.estimates)]
        ph = np.array([r["p_hat"] for r in res])
        levels = float(np.mean([r["levels"] for r in res]))
        ns = settings.seeds
        row = dict(samples=n, seeds=ns, estimates=args.estimates, repeats=args.repeats,
                   mean_over_exact=float(ph.mean() / p), se=float(ph.std(ddof=1) / math.sqrt(len(ph)) / p),
                   iid_bias_prediction=(ns / (ns - 1)) ** levels,
                   t_coverage=float(np.mean([e["p_low"] <= p <= e["p_high"] for e in est])),
                   asym_coverage=float(np.mean([e["asym_low"] <= p <= (e["asym_high"] or math.inf)
                                                for e in est])),
                   cov_empirical=float(ph.std(ddof=1) / ph.mean()),
                   cov_au_beck=float(np.mean([r["cov"] for r in res])),
                   accept_mean=float(np.mean([a for r in res for a in r["accept"]])),
                   accept_min=float(min(a for r in res for a in r["accept"])),
                   levels=levels, env_steps_per_repeat=float(np.mean([r["env_steps"] for r in res])),
                   stops={k: sum(r["stop"] == k for r in res) for k in sorted({r["stop"] for r in res})},
                   roots=roots_per_level(res),
                   wall_s=wall)
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(dict(exact=p, a=A, t=T, quantile=args.quantile, seed=args.seed, rows=rows), f, indent=1)


if __name__ == "__main__":
    main()
