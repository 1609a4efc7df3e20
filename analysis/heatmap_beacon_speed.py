"""docs/findings.md figure: success rate over alpha_hat x beacon speed (a fraction of the
Theorem-3 bound; 1.0 is the bound), from a beacon_speed sweep.

    jaxherd sweep sweeps/beacon_speed.toml --out runs/beacon_speed
    python analysis/heatmap_beacon_speed.py runs/beacon_speed docs/figures/heatmap_beacon_speed.png

Also prints the success rate at, below and above the bound, per alpha_hat.
"""

import argparse

from jaxherd.plots import heatmap
from jaxherd.stats import load_cells, outcome_table


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", help="a sweep directory of sweeps/beacon_speed.toml")
    parser.add_argument("out", help="output image (.png, .pdf or .svg)")
    args = parser.parse_args(argv)
    heatmap(args.run_dir, "alpha_hat", "beacon_speed", out=args.out)
    cells, _, _ = load_cells(args.run_dir)
    band = cells["beacon_speed"].map(lambda b: "below" if b < 1 else ("at" if b == 1 else "above"))
    print(outcome_table(cells.assign(bound=band), ["alpha_hat", "bound"]))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
