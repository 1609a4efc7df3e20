"""Three 512-episode cells (the paper design, a fast-beacon design, the random world), saved so that
two commits can be compared bit for bit.

    PYTHONPATH=CHECKOUT_A python analysis/same_bits.py a.pkl
    PYTHONPATH=CHECKOUT_B python analysis/same_bits.py b.pkl --against a.pkl

prints, per cell, the summary fields equal in both, those that differ and those only the second has.
``--n N`` runs the three cells with N defenders (default 3).
"""

import argparse
import pickle

import numpy as np

from jaxherd import batch, scenarios
from jaxherd.types import Config

CELLS = (("paper", "paper", {}), ("fast", "paper", {"beacon_speed": 2.5, "alpha_hat": 0.8}),
         ("random", "random", {}))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", help="where to save this checkout's cells (pickle)")
    parser.add_argument("--against", help="the other checkout's saved cells, to compare with")
    parser.add_argument("--n", type=int, default=3, help="defenders (Config.N)")
    args = parser.parse_args()
    config = Config(N=args.n)
    cells = {name: batch.run_cell(scenario, config, scenarios.scenario_params(scenario, **over), 512,
                                  seed=0, cell=3)
             for name, scenario, over in CELLS}
    with open(args.out, "wb") as f:
        pickle.dump(cells, f)
    if args.against:
        with open(args.against, "rb") as f:
            other = pickle.load(f)
        for name, mine in cells.items():
            theirs = other[name]
            equal = [k for k in theirs if k in mine and np.array_equal(theirs[k], mine[k], equal_nan=True)]
            differ = sorted(set(theirs) - set(equal))
            print(f"{name}: {len(equal)} fields equal, differ: {differ or 'none'}, "
                  f"new: {sorted(set(mine) - set(theirs)) or 'none'}")


if __name__ == "__main__":
    main()
