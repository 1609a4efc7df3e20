"""Several subset-simulation runs of one cell (other seeds: independent repeats and level 0s)
checked against each other (docs/rare.md): every repeat of every run against the plain scores of
all the runs' level 0s pooled, by the check :func:`jaxherd.splitting.subset.combine` applies
within one run (``subset._pooled_refutations``, here on every level 0 whole: a repeat whose 95 %
bound of reaching a threshold is below the low end of the pooled plain share's Wilson 95 %
interval there is refuted), and at each repeat's thresholds what the other repeats put there
(their probability of reaching their shallowest threshold at or below it: a low estimate of
theirs at the same point, since reach only falls as the threshold does), and, for runs that
count them, how many of its level 0's samples each level still descends from (``lineages``).

    python analysis/rare_pool_runs.py runs/big_1x runs/big_1x_s1

Reads the checkpoints (``DIR/checkpoints/*_repeat*.pkl``) of runs of the same cell and settings.
"""

import argparse
import glob
import pickle

import numpy as np

from jaxherd.splitting import subset
from jaxherd.stats import wilson_interval


def _reach_at(b: float, thresholds, reach) -> str:
    """A repeat's reach at its shallowest threshold at or below ``b`` ("-": none)."""
    deeper = [q for t, q in zip(thresholds, reach, strict=True) if t <= b]
    return f"{max(deeper):.2g}" if deeper else "-"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dirs", nargs="+")
    args = ap.parse_args()
    names, runs = [], []
    for d in args.dirs:
        for path in sorted(glob.glob(f"{d}/checkpoints/*_repeat*.pkl")):
            with open(path, "rb") as f:
                runs.append(pickle.load(f))
            names.append(f"{d}:{path.rsplit('_', 1)[-1][:-4]}")
    # combine's pooled check, every run's level 0 whole (a result keeps only its lowest scores)
    results = [dict(thresholds=r.thresholds[:len(r.shares)], shares=r.shares, delta2=r.delta2,
                    plain_low=np.sort(r.plain).tolist(), plain=len(r.plain)) for r in runs]
    refuted = subset._pooled_refutations(results)
    plain = np.concatenate([r.plain for r in runs])
    reach = [np.exp(np.cumsum(np.log(r.shares))) for r in runs]
    print(f"{len(runs)} repeats, {len(plain)} plain level-0 scores pooled")
    for i, (name, res) in enumerate(zip(names, results, strict=True)):
        verdict = f"refuted (bound {refuted[i]:.2g})" if i in refuted else "not refuted"
        lineages = getattr(runs[i], "lineages", [])  # empty: a run from before lineages
        follows = f", lineages {' '.join(map(str, lineages[1:]))}" if lineages else ""
        print(f"{name}: stop {runs[i].stop}, {verdict}{follows}")
        for k, b in enumerate(res["thresholds"]):
            hits = int(np.sum(plain <= b))
            bound = subset._bound95(res["shares"][:k + 1], res["delta2"][:k + 1])
            others = [_reach_at(b, o["thresholds"], reach[j]) for j, o in enumerate(results) if j != i]
            print(f"    {b:.3f}: {reach[i][k]:.2g} (95 % {bound:.2g}), plain {hits} (Wilson 95 % low "
                  f"{wilson_interval(hits, len(plain))[0]:.2g}), others {' '.join(others)}")
    print("(each threshold: the repeat's reach and its 95 % bound, the pooled plain scores at or below it,"
          " each other repeat's reach at its shallowest threshold at or below it; refuted where a bound"
          " is below the Wilson low end)")


if __name__ == "__main__":
    main()
