"""Several subset-simulation runs of one cell (other seeds: independent repeats and level 0s)
checked against each other (docs/rare.md): every repeat of every run against the plain scores of
all the runs' level 0s pooled, by the check :func:`jaxherd.splitting.subset.combine` applies
within one run (``subset._pooled_refutations``, here on every level 0 whole: a repeat whose 95 %
bound of reaching a threshold is below the low end of the pooled plain share's Wilson 95 %
interval there is refuted), and at each repeat's thresholds what the other repeats put there
(their probability of reaching their shallowest threshold at or below it: a low estimate of
theirs at the same point, since reach only falls as the threshold does), and, for runs that
count them, how many of its level 0's samples each level still descends from (``lineages``).

    python analysis/rare_pool_runs.py runs/big_1x runs/big_1x_s1 --plot docs/figures/rare_reach_1x.png

``--plot`` draws each repeat's probability of reaching its thresholds against the threshold, over
the pooled plain scores' empirical share at or below it with its Wilson 95 % band.

Reads the checkpoints (``DIR/checkpoints/*_repeat*.pkl``) of runs of the same cell and settings.
"""

import argparse
import glob
import pickle
from pathlib import Path

import numpy as np

from jaxherd.splitting import subset
from jaxherd.stats import wilson_interval


def _reach_at(b: float, thresholds, reach) -> str:
    """A repeat's reach at its shallowest threshold at or below ``b`` ("-": none)."""
    deeper = [q for t, q in zip(thresholds, reach, strict=True) if t <= b]
    return f"{max(deeper):.2g}" if deeper else "-"


def _plot(path: str, names, runs, reach, refuted, plain) -> None:
    """The figure of ``--plot``: every repeat's reach at its thresholds (dashed where the pooled plain
    scores refute it) over the pooled plain share at or below each score, with its Wilson band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = np.sort(plain)
    k = np.arange(1, len(s) + 1)
    low, high = wilson_interval(k, len(s))
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.fill_between(s, low, high, step="post", color="0.85", label=f"plain, {len(s):,} pooled (Wilson 95 %)")
    ax.step(s, k / len(s), where="post", color="k", lw=1.0)
    for i, (name, r) in enumerate(zip(names, runs, strict=True)):
        ax.plot(r.thresholds[:len(r.shares)], reach[i], "o-" if i not in refuted else "o--", ms=3, lw=1.0,
                label=f"{name} ({r.stop}{', refuted' if i in refuted else ''})")
    ax.set_yscale("log")
    ax.set_xlim(0.0, max(max(r.thresholds) for r in runs) * 1.05)
    ax.set_ylim(min(min(q) for q in reach) / 3, 0.05)
    ax.set_xlabel("score threshold b [m] (the attacker's inward distance to the fence)")
    ax.set_ylabel("P(score <= b)")
    ax.legend(fontsize=6, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--plot", help="a PNG of every repeat's reach over the pooled plain scores' share")
    args = ap.parse_args()
    names, runs = [], []
    for d in args.dirs:
        for path in sorted(glob.glob(f"{d}/checkpoints/*_repeat*.pkl")):
            with open(path, "rb") as f:
                runs.append(pickle.load(f))
            names.append(f"{Path(d).name}:{path.rsplit('_', 1)[-1][:-4]}")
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
    if args.plot:
        _plot(args.plot, names, runs, reach, refuted, plain)


if __name__ == "__main__":
    main()
