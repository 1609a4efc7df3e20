"""Several subset-simulation runs of one cell (other seeds: independent repeats and level 0s)
checked against each other (docs/rare.md): every repeat of every run against the plain scores of
all the runs' level 0s pooled, the rule :func:`jaxherd.splitting.subset.combine` applies within
one run (a repeat whose 95 % bound of reaching a threshold is below the low end of the pooled plain
share's Wilson 95 % interval there is refuted), and at each repeat's thresholds what the other
repeats put there (their probability of reaching their shallowest threshold at or below it: a low
estimate of theirs at the same point, since reach only falls as the threshold does).

    python analysis/rare_pool_runs.py runs/big_1x runs/big_1x_s1

Reads the checkpoints (``DIR/checkpoints/*_repeat*.pkl``) of runs of the same cell and settings.
"""

import argparse
import glob
import pickle

import numpy as np

from jaxherd.splitting import subset
from jaxherd.stats import wilson_interval


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dirs", nargs="+")
    args = ap.parse_args()
    runs = []
    for d in args.dirs:
        for path in sorted(glob.glob(f"{d}/checkpoints/*_repeat*.pkl")):
            with open(path, "rb") as f:
                run = pickle.load(f)
            runs.append((f"{d}:{path.rsplit('_', 1)[-1][:-4]}", run.thresholds[:len(run.shares)],
                         run.shares, run.delta2, np.asarray(run.plain, np.float64), run.stop))
    plain = np.concatenate([r[4] for r in runs])
    print(f"{len(runs)} repeats, {len(plain)} plain level-0 scores pooled")
    for name, thresholds, shares, delta2, _, stop in runs:
        reach = np.exp(np.cumsum(np.log(shares)))
        refuted = None
        cells = []
        for k, b in enumerate(thresholds):
            hits = int(np.sum(plain <= b))
            low, high = wilson_interval(hits, len(plain))
            bound = subset._bound95(shares[:k + 1], delta2[:k + 1])
            others = []
            for other, t2, s2, *_ in runs:
                if other == name:
                    continue
                r2 = np.exp(np.cumsum(np.log(s2)))
                deeper = [p for t, p in zip(t2, r2, strict=True) if t <= b]
                others.append(f"{max(deeper):.2g}" if deeper else "-")
            cells.append(f"{b:.3f}: {reach[k]:.2g} (95 % {bound:.2g}), plain {hits}, "
                         f"others {' '.join(others)}")
            if refuted is None and bound < float(low):
                refuted = (b, float(high))
        verdict = f"refuted at {refuted[0]:.3f} (bound {refuted[1]:.2g})" if refuted else "not refuted"
        print(f"{name}: stop {stop}, {verdict}")
        for c in cells:
            print(f"    {c}")
    print("(each threshold: the repeat's reach and its 95 % bound, the pooled plain scores at or below it,"
          " each other repeat's reach at its shallowest threshold at or below it)")


if __name__ == "__main__":
    main()
