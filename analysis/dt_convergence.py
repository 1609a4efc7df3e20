"""docs/findings.md table: does the control period change the outcome rates?

    jaxherd sweep sweeps/dt_convergence.toml --out runs/dt_convergence
    python analysis/dt_convergence.py runs/dt_convergence

For every design (the axes other than ``dt``) and every outcome that occurs,
prints the rate at each dt with its Wilson 95 % interval, and whether the
interval at the largest dt overlaps the one at the smallest dt (the
finest period standing in for continuous time).
"""

import argparse

import numpy as np

from jaxherd.stats import load_cells, wilson_interval
from jaxherd.types import OUTCOMES


def convergence_table(run_dir) -> str:
    """Markdown: one row per design and outcome, one column per dt, and the overlap verdict."""
    cells, axes, _ = load_cells(run_dir)
    if "dt" not in axes:
        raise ValueError(f"{run_dir}: dt is not an axis of this sweep (axes: {', '.join(axes)})")
    designs = [a for a in axes if a != "dt"]
    dts = sorted(cells["dt"].unique(), reverse=True)
    head = [*designs, "outcome", *(f"dt {dt:g} s" for dt in dts), f"{dts[0]:g} vs {dts[-1]:g}"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, group in cells.groupby(designs, sort=True) if designs else [((), cells)]:
        key = key if isinstance(key, tuple) else (key,)
        by_dt = group.set_index("dt")
        for outcome in OUTCOMES:
            column = f"{outcome}_rate"
            if column not in by_dt or not (by_dt[column] > 0).any():
                continue
            n = by_dt.loc[dts, "n"].to_numpy(np.float64)
            k = np.rint(by_dt.loc[dts, column].to_numpy(np.float64) * n)
            low, high = wilson_interval(k, n)
            rates = [f"{k_ / n_:.3f} [{lo:.3f}, {hi:.3f}]" for k_, n_, lo, hi in zip(k, n, low, high,
                                                                                     strict=True)]
            overlap = low[0] <= high[-1] and low[-1] <= high[0]
            lines.append("| " + " | ".join([*(f"{v:g}" for v in key), outcome, *rates,
                                            "overlap" if overlap else "**differ**"]) + " |")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", help="a sweep directory with a dt axis")
    args = parser.parse_args(argv)
    try:
        print(convergence_table(args.run_dir))
    except ValueError as err:
        parser.error(str(err))


if __name__ == "__main__":
    main()
