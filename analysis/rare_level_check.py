"""A second look at subset simulation's levels (docs/rare.md): plain Monte-Carlo of the same
latent episodes (z i.i.d., the model's own law) gives P(score <= b) for each threshold b a run's
repeats reached, beside the probability the repeats put on reaching it.

    python analysis/rare_level_check.py runs/rare_breach/rare/cell-000000 --samples 10000 \\
        --out runs/level_check_1x.json

Reads the cell's ``run.json`` (scenario, overrides, config, score, seed, cell, lanes) and its
checkpoints, draws ``--samples`` samples (keys of root ids from 10**9 on, apart from the
run's; z standard normal from the stream ``[--seed, PLAIN_STREAM]``, :data:`BATCH` samples at a
time) through
:class:`jaxherd.splitting.episodes.LatentEpisodes` with the run's latent options, and prints,
per repeat and level, the threshold, the repeat's P(reach) (the product of its shares) and
the plain share below the threshold with its Wilson 95 % interval, then the plain samples
with the lowest scores (where and how their episodes came closest).
"""

import argparse
import glob
import json
import pickle
from pathlib import Path

import numpy as np

from jaxherd.splitting import episodes
from jaxherd.stats import wilson_interval
from jaxherd.types import OUTCOMES

BATCH = 500
"""Samples evaluated at a time (z of the normal noise law is 32,562 numbers a sample at dt = 0.05 s)."""

PLAIN_STREAM = 2**31 - 1
"""The z stream's second word: a repeat index no run uses. (NumPy's seed sequences drop trailing
zero words, so ``default_rng(0)``, what this script drew before, is ``default_rng([0, 0, 0])``: the
z of repeat 0's level 0 at seed 0, whose episodes, where the key drives nothing that matters, are
the same.)"""

LOWEST = 5
"""The lowest-scoring plain samples printed: root id, score, the period it was reached at, outcome."""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("cell", help="a rare cell's directory (run.json, checkpoints/)")
    ap.add_argument("--samples", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    cell = Path(args.cell)
    run = json.loads((cell / "run.json").read_text())
    rows, scores = [], None
    for path in sorted(glob.glob(str(cell / "checkpoints" / "*_repeat*.pkl"))):
        strategy = Path(path).name.split("_repeat")[0]
        with open(path, "rb") as f:
            rep = pickle.load(f)
        if scores is None:
            system = episodes.latent_system(run, strategy)
            rng, parts = np.random.default_rng([args.seed, PLAIN_STREAM]), []
            for lo in range(0, args.samples, BATCH):  # the episodes' scores only, a batch at a time
                ids = 10**9 + np.arange(lo, min(lo + BATCH, args.samples))
                ext = system.run(system.keys(ids), rng.standard_normal((len(ids), system.dim)))
                periods = np.asarray(ext.path)
                parts.append(np.stack([ids, np.min(periods, axis=1), np.argmin(periods, axis=1),
                                       np.asarray(ext.steps), np.asarray(ext.final.outcome)], axis=1))
            table = np.concatenate(parts)
            scores = table[:, 1]
            low = table[np.argsort(scores)[:LOWEST]]
            lowest = [dict(root=int(r), score=float(sc), closest=int(c), steps=int(st),
                           outcome=OUTCOMES[int(o)]) for r, sc, c, st, o in low]
        reach = 1.0
        for level, (b, c) in enumerate(zip(rep.thresholds, rep.shares, strict=True), 1):
            reach *= c
            hits = int(np.sum(scores <= b))
            low, high = wilson_interval(hits, len(scores))
            share = hits / len(scores)
            rows.append(dict(repeat=Path(path).name, level=level, threshold=b, reach=reach, plain=share,
                             plain_low=float(low), plain_high=float(high), hits=hits))
            print(f"{Path(path).name} level {level}: b = {b:.4g}, P(reach) {reach:.3g}, plain "
                  f"{hits}/{len(scores)} = {share:.3g} ({low:.3g} .. {high:.3g})")
    print(f"plain: min score {scores.min():.4g}, {int(np.sum(scores <= 0))} events in {len(scores)}")
    for row in lowest:
        print(f"  root {row['root']}: score {row['score']:.4g} reached at period {row['closest']} of "
              f"{row['steps']}, {row['outcome']}")
    if args.out:
        Path(args.out).write_text(json.dumps(dict(cell=str(cell), samples=args.samples, rows=rows,
                                                  min_score=float(scores.min()), lowest=lowest,
                                                  events=int(np.sum(scores <= 0))), indent=1))


if __name__ == "__main__":
    main()
