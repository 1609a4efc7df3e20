"""docs/worlds.md table: success rate per attacker strategy on the paper design.

    python analysis/strategy_success.py --episodes 1000 --json docs/strategy_success.json

For each world (``paper``: the Section V layout; ``random``: a different world
every episode) and each strategy, ``--episodes`` episodes with the Table I
design run through :func:`jaxherd.batch.run_batch` in chunks of
``--chunk`` (one compile per world). Episode keys are
``episode_key(seed, cell, e)`` with cell = 10 * world index + strategy index,
so any row can be replayed with ``jaxherd run --scenario WORLD --seed S
--cell C --episode E --set w_paper=0 --set w_<strategy>=1``.

Prints two markdown tables: outcomes per world and strategy (success with its
95 % Wilson interval), and random-world success by escape range R_e.
"""

import argparse
import json
import sys
import time

import numpy as np

from jaxherd import batch
from jaxherd.scenarios import Scenario
from jaxherd.stats import wilson_interval
from jaxherd.types import OUTCOMES, STRATEGIES, SUCCESS, Config, strategy_weights

WORLDS = ("paper", "random")
R_E_BINS = (0.5, 0.7, 0.9, 1.2)


def run(world: str, strategy: str, cell: int, episodes: int, chunk: int, seed: int) -> dict:
    """Summaries of ``episodes`` episodes of one world and strategy, as NumPy arrays."""
    scenario = Scenario.resolve(world, strategy_weights(strategy))
    return batch.run_cell(scenario.name, Config(), scenario.params(), episodes, seed=seed, cell=cell,
                          chunk=chunk)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000, help="episodes per world and strategy")
    parser.add_argument("--chunk", type=int, default=500, help="episodes per compiled batch")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="also write the counts here")
    args = parser.parse_args(argv)

    rows, pooled = [], []
    for w, world in enumerate(WORLDS):
        for s, strategy in enumerate(STRATEGIES):
            t0 = time.perf_counter()
            out = run(world, strategy, 10 * w + s, args.episodes, args.chunk, args.seed)
            n = len(out["outcome"])
            counts = {name: int(np.sum(out["outcome"] == i)) for i, name in enumerate(OUTCOMES)}
            ok = out["outcome"] == SUCCESS
            lo, hi = (float(b) for b in wilson_interval(counts["success"], n))
            escort = float(np.median(out["escort_time"][ok])) if ok.any() else None
            rows.append(dict(world=world, strategy=strategy, cell=10 * w + s, n=n, **counts,
                             ci_low=lo, ci_high=hi, median_escort_time=escort))
            if world == "random":
                pooled.append(out)
            print(f"{world} {strategy}: {counts['success']}/{n} in {time.perf_counter() - t0:.0f} s",
                  file=sys.stderr)

    shown = [o for o in OUTCOMES if o != "success" and any(r[o] for r in rows)]
    print("| world | strategy | n | success [95 % CI] | " + " | ".join(shown) + " | median escort [s] |")
    print("|---|---|---|---|" + "---|" * len(shown) + "---|")
    for r in rows:
        esc = f"{r['median_escort_time']:.1f}" if r["median_escort_time"] is not None else "-"
        print(f"| {r['world']} | {r['strategy']} | {r['n']} | {100 * r['success'] / r['n']:.1f} % "
              f"[{100 * r['ci_low']:.1f}, {100 * r['ci_high']:.1f}] | "
              + " | ".join(str(r[o]) for o in shown) + f" | {esc} |")

    R_e = np.concatenate([o["escape_range"] for o in pooled])
    outcome = np.concatenate([o["outcome"] for o in pooled])
    print("\n| random world, all strategies: R_e [m] | n | success | contact |")
    print("|---|---|---|---|")
    for lo, hi in zip(R_E_BINS[:-1], R_E_BINS[1:], strict=True):
        on = (R_e >= lo) & (R_e < hi)
        n = int(on.sum())
        print(f"| [{lo}, {hi}) | {n} | {100 * np.mean(outcome[on] == SUCCESS):.1f} % | "
              f"{100 * np.mean(outcome[on] == OUTCOMES.index('contact')):.1f} % |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(dict(seed=args.seed, episodes=args.episodes, rows=rows), fh, indent=2)


if __name__ == "__main__":
    main()
