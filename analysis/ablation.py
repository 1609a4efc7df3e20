"""Ablation of the corrected controller: each correction removed alone.

    python analysis/ablation.py --episodes 1000 [--json docs/ablation.json]

For the corrected controller and each variant of ``Config.ablate``
(:data:`jaxherd.types.ABLATIONS`), ``--episodes`` randomised paper episodes
(Table I design) run through :func:`jaxherd.batch.run_batch` in chunks of
``--chunk`` (one compile per variant). Every variant plays the same episodes:
keys ``episode_key(seed, 0, e)``. Prints a markdown table: success with its 95 %
Wilson interval, breach, contact and the other outcomes' rates, and the 5 %,
50 % and 95 % quantiles of min_J over the episodes whose escort started.
"""

import argparse
import json
import sys
import time

import numpy as np

from jaxherd import batch
from jaxherd.scenarios import Scenario
from jaxherd.stats import wilson_interval
from jaxherd.types import ABLATIONS, OUTCOMES, Config

QUANTILES = (0.05, 0.5, 0.95)


def run(ablate: str, episodes: int, chunk: int, seed: int) -> dict:
    """Summaries of ``episodes`` paper episodes with one correction removed, as NumPy arrays."""
    paper = Scenario.resolve("paper")
    return batch.run_cell(paper.name, Config(ablate=ablate), paper.params(), episodes, seed=seed, chunk=chunk)


def row(ablate: str, out: dict) -> dict:
    n = len(out["outcome"])
    rates = {name: float(np.mean(out["outcome"] == i)) for i, name in enumerate(OUTCOMES)}
    lo, hi = (float(b) for b in wilson_interval(int(np.sum(out["outcome"] == 0)), n))
    escorted = out["escort_time"] > 0
    q = np.quantile(out["min_J"][escorted], QUANTILES) if escorted.any() else [float("nan")] * 3
    quantiles = {f"min_J_q{round(100 * a):02d}": float(v) for a, v in zip(QUANTILES, q, strict=True)}
    return dict(ablate=ablate or "none (corrected)", n=n, **rates, ci_low=lo, ci_high=hi,
                escorted=int(escorted.sum()), **quantiles)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000, help="episodes per variant")
    parser.add_argument("--chunk", type=int, default=500, help="episodes per compiled batch")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="also write the rows here")
    args = parser.parse_args(argv)

    rows = []
    for ablate in ("", *ABLATIONS):
        t0 = time.perf_counter()
        rows.append(row(ablate, run(ablate, args.episodes, min(args.chunk, args.episodes), args.seed)))
        print(f"{rows[-1]['ablate']}: success {rows[-1]['success']:.3f} in {time.perf_counter() - t0:.0f} s",
              file=sys.stderr)

    others = [o for o in OUTCOMES if o not in ("success", "breach", "contact") and any(r[o] for r in rows)]
    print("| correction removed | n | success [95 % CI] | breach | contact | " + " | ".join(others)
          + " | min_J q05 / q50 / q95 [m] |")
    print("|---|---|---|---|---|" + "---|" * len(others) + "---|")
    for r in rows:
        cols = " | ".join(f"{r[o]:.3f}" for o in others)
        print(f"| {r['ablate']} | {r['n']} | {r['success']:.3f} [{r['ci_low']:.3f}, {r['ci_high']:.3f}] | "
              f"{r['breach']:.3f} | {r['contact']:.3f} | {cols}{' | ' if others else ''}"
              f"{r['min_J_q05']:.3f} / {r['min_J_q50']:.3f} / {r['min_J_q95']:.3f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(episodes=args.episodes, seed=args.seed, rows=rows), f, indent=2)
            f.write("\n")


if __name__ == "__main__":
    main()
