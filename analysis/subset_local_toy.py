"""Local moves on the timed Gaussian tail of tests/test_subset.py (docs/rare.md, "Local moves"): the
mean of 100 repeats against the exact 1e-6, and the invariance of one level's kernel.

    PYTHONPATH=$PWD python analysis/subset_local_toy.py global local local_own local_closest

For each law of the cut (``subset.MOVES``): 100 repeats of N = 1000, p0 = 0.1 (seed 7), their mean
over the exact value with its standard error, the repeats' mean Au-Beck c.o.v. and their spread;
then 40 levels of N = 2000 chains started from exact samples of ``a . z >= 1.5`` (rejection
sampling, spread 0.9) at the fixed threshold, and the mean of ``a . z``, of z[0] (it decides
which coordinates are read) and the variance of z[3] (never read where z[0] <= 0) over every
sample of the chains: an invariant kernel keeps the exact values, 1.9387, 0 and 1.
"""

import sys
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_subset import _Timed  # noqa: E402

from jaxherd.splitting import subset  # noqa: E402


def main():
    toy = _Timed()
    p = subset.exact_tail(toy.a, toy.t)
    c = 1.5
    rng = np.random.default_rng(0)
    for moves in sys.argv[1:]:
        settings = subset.SubsetSettings(particles=1000, quantile=0.1, repeats=100, moves=moves, seed=7)
        combined, reps = subset.estimate(toy, settings)
        ph = np.array(combined["p_hats"])
        se, spread = ph.std(ddof=1) / np.sqrt(len(ph)) / p, ph.std(ddof=1) / ph.mean()
        print(f"{moves}: mean / exact {ph.mean() / p:.3f} (se {se:.3f}), "
              f"mean c.o.v. {np.mean([r['cov'] for r in reps]):.3f}, spread {spread:.3f}, "
              f"stops {combined['stops']}, levels {combined['levels']:.2f}")
        y, z0, z3 = [], [], []
        for rep in range(40):
            n = 2000
            z = rng.standard_normal((20 * n, toy.dim))
            z = z[z @ toy.a >= c][:n]
            keys = toy.keys(np.arange(n))
            level_settings = subset.SubsetSettings(particles=n, quantile=0.1, moves=moves, seed=rep)
            run = subset._start(level_settings, np.arange(n), keys, z, toy.evaluate(keys, z))
            run.sigma = 0.9
            level = subset._Level(level_settings, rep, run, toy.t - c)
            for m in range(level.moves):
                k, proposed = level.proposal(m)
                level.take(m, toy.evaluate(k, proposed))
            samples = level.samples()[2]
            y.append(samples @ toy.a)
            z0.append(samples[:, 0])
            z3.append(samples[:, 3])
        print(f"  one level's kernel from exact samples: E[a.z] {np.concatenate(y).mean():.4f} (exact "
              f"{stats.norm.pdf(c) / stats.norm.sf(c):.4f}), E[z0] {np.concatenate(z0).mean():+.4f}, "
              f"Var[z3] {np.concatenate(z3).var():.4f}")


if __name__ == "__main__":
    main()
