"""docs/controller.md table: the printed against the corrected controller, from a sweep
with ``controller`` among its axes (e.g. ``controller = ["corrected", "printed"]``
beside ``alpha_hat``).

    python analysis/controller_table.py runs/controllers

Prints the outcomes per controller (pooled over the other axes) and per
controller and alpha_hat when alpha_hat is an axis.
"""

import argparse

from jaxherd.stats import load_cells, outcome_table


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", help="a sweep directory with a controller axis")
    args = parser.parse_args(argv)
    cells, axes, _ = load_cells(args.run_dir)
    if "controller" not in axes:
        parser.error(f"{args.run_dir}: controller is not an axis of this sweep (axes: {', '.join(axes)})")
    print(outcome_table(cells, ["controller"]))
    if "alpha_hat" in axes:
        print()
        print(outcome_table(cells, ["controller", "alpha_hat"]))


if __name__ == "__main__":
    main()
