"""docs/findings.md figure: success rate over alpha_hat x K_p, from a paper_grid sweep.

    jaxherd sweep sweeps/paper_grid.toml --out runs/paper_grid
    python analysis/heatmap_paper_grid.py runs/paper_grid docs/figures/heatmap_paper_grid.png

Also prints the numbers behind docs/findings.md: the pooled success rate
where the theory guarantees success and where it does not, the smallest
alpha_hat reaching 95 % for each K_p, and the commonest failures.
"""

import argparse

import pandas as pd

from jaxherd.plots import heatmap
from jaxherd.stats import RATE_METRICS, aggregate_cells, load_cells


def findings(run_dir) -> str:
    """The paper_grid numbers quoted in docs/findings.md, as text."""
    cells, _, _ = load_cells(run_dir)
    lines = []
    for guaranteed, part in cells.groupby("theory_guarantee"):
        agg = aggregate_cells(part.assign(all=True), ["all"]).iloc[0]
        lines.append(f"theory_guarantee={guaranteed}: {agg['successes']}/{agg['n']} = "
                     f"{agg['success_rate']:.4f} [{agg['ci_low']:.4f}, {agg['ci_high']:.4f}]")
    grid = aggregate_cells(cells, ["alpha_hat", "K_p"])
    for k_p, part in grid.groupby("K_p"):
        ok = part[part["ci_low"] >= 0.95]["alpha_hat"]
        first = f"{ok.min():g}" if len(ok) else "none"
        lines.append(f"K_p={k_p:g}: smallest alpha_hat with ci_low >= 0.95: {first}")
    fails = [m for m in RATE_METRICS[1:] if m in grid.columns]
    counts = pd.Series({m: float((grid[m] * grid["n"]).sum()) for m in fails}).sort_values(ascending=False)
    seen = [f"{m.removesuffix('_rate')} {c:.0f}" for m, c in counts.items() if c > 0]
    lines.append("failures over the grid: " + (", ".join(seen) or "none"))
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", help="a sweep directory of sweeps/paper_grid.toml")
    parser.add_argument("out", help="output image (.png, .pdf or .svg)")
    args = parser.parse_args(argv)
    heatmap(args.run_dir, "alpha_hat", "K_p", out=args.out)
    print(findings(args.run_dir))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
