"""docs/findings.md table and figure: outcomes per attacker strategy, from a strategies sweep.

    jaxherd sweep sweeps/strategies.toml --out runs/strategies
    python analysis/strategy_table.py runs/strategies docs/figures/heatmap_strategies.png

Prints the per-strategy markdown table (pooled over alpha_hat) and draws the
success rate over alpha_hat x strategy.
"""

import argparse

from jaxherd.plots import heatmap
from jaxherd.stats import outcome_table


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", help="a sweep directory of sweeps/strategies.toml")
    parser.add_argument("out", help="output image (.png, .pdf or .svg)")
    args = parser.parse_args(argv)
    heatmap(args.run_dir, "alpha_hat", "strategy", out=args.out)
    print(outcome_table(args.run_dir, ["strategy"]))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
