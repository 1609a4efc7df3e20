"""Where the repeats of a rare sweep's cells (or of ``jaxherd rare`` runs) ended (docs/rare.md).

    python analysis/rare_ties.py runs/rare_breach/rare/cell-*

Reads every repeat's last checkpoint of each given ``jaxherd rare`` directory and prints,
per repeat: how it stopped, its levels, how many final particles share the most common
score (the tie that made it extinct) and that score, the period at which their paths
reach it (``argmin``), the periods they continue from (their last branching, ``base``)
and the first escort period (the first finite score) and median end of the particles.
The last line counts the tied particles whose minimum lies before their last branching:
copied from their parent, with no continuation below it.
"""

import argparse
import pickle
from pathlib import Path

import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dirs", nargs="+")
    args = ap.parse_args()
    print("| run | repeat | stop | levels | tied | their score | argmin | base | escort start "
          "| end (median) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    inherited = tied_total = 0
    for d in args.dirs:
        for f in sorted(Path(d, "checkpoints").glob("*_repeat*.pkl")):
            with open(f, "rb") as fh:
                run = pickle.load(fh)
            score = run.path.min(axis=1)
            values, counts = np.unique(score, return_counts=True)
            common = values[np.argmax(counts)]
            tied = score == common
            finite = np.isfinite(run.path)
            first = np.argmax(finite, axis=1)
            argmin = np.argmin(np.where(finite, run.path, np.inf), axis=1)
            end = finite.shape[1] - np.argmax(finite[:, ::-1], axis=1)
            tied_total += int(tied.sum())
            inherited += int(np.sum(argmin[tied] < run.base[tied]))
            print(f"| {Path(d).name} | {f.stem} | {run.stop} | {run.level} "
                  f"| {int(tied.sum())} of {score.size} "
                  f"| {common:.4f} | {sorted(set(argmin[tied].tolist()))[:3]} "
                  f"| {sorted(set(run.base[tied].tolist()))[:3]} | {sorted(set(first[tied].tolist()))[:3]} "
                  f"| {int(np.median(end))} |")
    print(f"{inherited} of {tied_total} tied particles reach their score before their last branching "
          f"(argmin < base: a minimum copied from the parent, no continuation below it)")


if __name__ == "__main__":
    main()
