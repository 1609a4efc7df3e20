"""Where subset-simulation repeats run before ``min_lineages`` would have stopped under it
(docs/rare.md, "A level's lineages"): a repeat stops as ``stuck`` after the first level whose
samples descend from fewer than ``min(Ns, min_lineages)`` of level 0's samples, and its bound
is then the 95 % upper bound of reaching the threshold that level was run at (the shares of the
levels before it), which lifts its cell's interval as a stuck repeat's does.

    python analysis/rare_lineage_rule.py runs/huge_1x runs/huge_2x --min-lineages 10

Reads the checkpoints (``DIR/checkpoints/*_repeat*.pkl``) and their run's settings; the levels up
to that one are the same samples under the rule (it changes no draw), but their ``delta^2`` are
what the run computed: grouped by root under key moves in runs from before the grouped gamma
counted lineages, so the bound printed is that run's, not a rerun's.
"""

import argparse
import json
import math
from pathlib import Path

from jaxherd.splitting import ams, subset


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--min-lineages", type=int, default=10)
    args = ap.parse_args()
    for d in args.dirs:
        settings = json.loads((Path(d) / "run.json").read_text())["settings"]
        least = subset.SubsetSettings(**{**settings, "min_lineages": args.min_lineages}).least_lineages
        print(f"{d}: the fewest lineages a level may hold: {least}")
        bounds = []
        paths = sorted(Path(d, "checkpoints").glob("*_repeat*.pkl"))
        for path, run in zip(paths, ams.load_runs(paths), strict=True):
            lineages = getattr(run, "lineages", [])
            thin = next((k for k in range(1, len(lineages)) if lineages[k] < least), None)
            name = path.name
            if thin is None:
                print(f"  {name}: lineages {lineages[1:]}: as run ({run.stop})")
                continue
            bound = subset._bound95(run.shares[:thin], run.delta2[:thin])
            reach = math.exp(subset._log_reach(run.shares[:thin]))
            bounds.append(bound)
            print(f"  {name}: lineages {lineages[1:]}: stuck at level {thin} (threshold "
                  f"{run.thresholds[thin - 1]:.4g} m, P(reach) {reach:.3g}, 95 % bound {bound:.3g}; "
                  f"as run: {run.stop} after level {run.level})")
        if bounds:
            print(f"  the cell's high end at least {max(bounds):.3g}")


if __name__ == "__main__":
    main()
