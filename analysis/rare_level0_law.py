"""Is a subset-simulation run's level 0 the model's own law? (docs/rare.md, the curve's second look.)

    python analysis/rare_level0_law.py runs/rare_breach/rare/cell-000000 --sets 8 --plain 6000

Draws level 0 of repeats ``0 .. sets - 1`` as :func:`jaxherd.splitting.subset.run_repeats` does
(root ids ``r N .. (r + 1) N - 1``, z from ``default_rng([seed, r, 0])``) and ``--plain`` samples
of other keys (root ids from 10**9) and z (``default_rng(--seed)``), all through the cell's
:class:`jaxherd.splitting.episodes.LatentEpisodes`, and prints each set's level-1 threshold (its
``N p0``-th smallest score) with the plain share below it (a ``Beta(N p0, N - N p0 + 1)`` draw
under the same law: mean p0), the two samples' two-sided Kolmogorov-Smirnov test and a few
quantiles of each.
"""

import argparse
import json
from pathlib import Path

import numpy as np
from scipy import stats

from jaxherd.splitting import episodes

BATCH = 500


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("cell", help="a rare cell's directory (run.json)")
    ap.add_argument("--sets", type=int, default=8)
    ap.add_argument("--plain", type=int, default=6000)
    ap.add_argument("--seed", type=int, default=123)
    args = ap.parse_args()
    run = json.loads((Path(args.cell) / "run.json").read_text())
    system = episodes.latent_system(run, "paper")
    n, p0, seed = run["settings"]["particles"], run["settings"]["quantile"], run["settings"]["seed"]
    if run["settings"].get("first"):
        raise SystemExit("rare_level0_law.py: a run whose level 0 is larger (first) is checked against "
                         "its own plain scores (rare_subset_levels.py)")

    def scores(ids, z):
        return np.min(np.asarray(system.run(system.keys(ids), z).path), axis=1)

    level0 = [scores(r * n + np.arange(n), np.random.default_rng([seed, r, 0]).standard_normal(
        (n, system.dim))) for r in range(args.sets)]
    rng = np.random.default_rng(args.seed)
    plain = np.concatenate([scores(10**9 + np.arange(lo, min(lo + BATCH, args.plain)),
                                   rng.standard_normal((min(BATCH, args.plain - lo), system.dim)))
                            for lo in range(0, args.plain, BATCH)])
    k = int(round(n * p0))
    shares = []
    for r, s in enumerate(level0):
        b = float(np.sort(s)[k - 1])
        shares.append(float(np.mean(plain <= b)))
        print(f"repeat {r}: level-1 threshold {b:.4f}, plain share below it {shares[-1]:.3f}")
    sd = float(stats.beta(k, n - k + 1).std())
    print(f"shares: mean {np.mean(shares):.3f}, s.d. {np.std(shares, ddof=1):.3f} "
          f"(a quantile of {n}: {sd:.4f})")
    pooled = np.concatenate(level0)
    print(f"Kolmogorov-Smirnov, level 0 ({len(pooled)}) against plain ({len(plain)}): "
          f"{stats.ks_2samp(pooled, plain)}")
    for name, x in (("level 0", pooled), ("plain", plain)):
        q = np.round(np.quantile(x, [0.01, 0.05, 0.1, 0.5]), 4).tolist()
        print(f"{name} quantiles 1, 5, 10, 50 %: {q}")


if __name__ == "__main__":
    main()
