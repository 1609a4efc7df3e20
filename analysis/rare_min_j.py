"""How the judgment function's minimum separates the outcomes of the docs/rare.md cell.

    python analysis/rare_min_j.py

32,768 plain episodes (seed 77) of the paper scenario at dt = 0.1 s, K_p =
1.25, beacons at 1.975 x the bound, horizon 2000: per outcome, the count,
the 5/50/95 % quantiles of ``min_J``, the share with ``min_J <= 0`` and the
median ``min_gap``.
"""

import numpy as np

from jaxherd import batch, scenarios
from jaxherd.types import OUTCOMES, Config


def main():
    resolved = scenarios.Scenario.resolve("paper", dict(beacon_speed=1.975, K_p=1.25), 0.1)
    config = Config(dt=0.1, horizon=2000)
    out = batch.run_cell("paper", config, resolved.params(), 32768, seed=77, chunk=16384)
    for code, name in enumerate(OUTCOMES):
        mask = out["outcome"] == code
        if mask.any():
            J = out["min_J"][mask]
            print(f"{name:<9} {mask.sum():>6}  min_J q05/q50/q95 {np.percentile(J, [5, 50, 95]).round(3)}  "
                  f"min_J <= 0: {np.mean(J <= 0):.3f}  median min_gap {np.median(out['min_gap'][mask]):.3f}")


if __name__ == "__main__":
    main()
