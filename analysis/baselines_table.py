"""docs/findings.md tables: every controller against dual_stage, from a baselines sweep.

    jaxherd sweep sweeps/baselines.toml --out runs/baselines
    python analysis/baselines_table.py runs/baselines
    python analysis/baselines_table.py runs/baselines runs/baselines_strategies   # pooled over both
    PYTHONPATH=examples python analysis/baselines_table.py runs/bring_your_own

Prints, per controller, design (alpha_hat) and speed ratio V_A / V_D, pooled over the
attacker strategies: the success rate with its Wilson 95 % interval, the paired success
difference against dual_stage at the same design with Newcombe's 95 % interval (the same
episodes: same world, same attacker), the breach rate (n/a for a controller that declares
no containment set), the contact, collision, intrusion and timeout rates, and the median
time to the safe area over the successful episodes; then the success rate per strategy.
Several directories (sweeps of the same grid over other strategies) are pooled, each
episode paired with the dual_stage episode of its own sweep.
"""

import argparse

import numpy as np
import pandas as pd

from jaxherd import controllers
from jaxherd.stats import paired_table, wilson_interval
from jaxherd.types import make_params

REFERENCE = "dual_stage"
KEYS = ["controller", "alpha_hat", "alpha_V"]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+",
                        help="sweep directories of sweeps/baselines*.toml (or bring_your_own.toml)")
    args = parser.parse_args(argv)
    runs = [pd.read_parquet(f"{d}/episodes") for d in args.run_dirs]
    offsets = np.cumsum([0] + [int(r["key_cell"].max()) + 1 for r in runs[:-1]])
    # Key indices of different sweeps apart, so that an episode pairs within its own sweep only.
    ep = pd.concat([r.assign(key_cell=r["key_cell"] + k) for r, k in zip(runs, offsets, strict=True)],
                   ignore_index=True)
    ep["alpha_V"] = (ep["V_A"] / 3.0).round(3)  # V_D = 3 m/s in these sweeps
    if "alpha_hat" not in ep:  # a sweep without the design axis runs Table I's
        ep["alpha_hat"] = round(float(make_params().alpha_hat), 3)
    order = {name: i for i, name in enumerate(ep["controller"].drop_duplicates())}
    paired = paired_table(ep, "controller", REFERENCE, KEYS).set_index(KEYS)
    rows = []
    for key, g in ep.groupby(KEYS, sort=False):
        n, k = len(g), int(g["success"].sum())
        low, high = wilson_interval(k, n)
        rate = g["outcome"].value_counts(normalize=True)
        has_set = "set" in controllers.get(key[0]).declares
        t = g.loc[g["success"], "event_time"]
        d = paired.loc[key]
        rows.append([*key, n, f"{k / n:.3f} [{low:.3f}, {high:.3f}]",
                     "—" if key[0] == REFERENCE else
                     f"{d['success_diff']:+.3f} [{d['diff_ci_low']:+.3f}, {d['diff_ci_high']:+.3f}]",
                     f"{rate.get('breach', 0.0):.3f}" if has_set else "n/a",
                     *(f"{rate.get(o, 0.0):.3f}" for o in ("contact", "collision", "intrusion", "timeout")),
                     f"{t.median():.1f}" if len(t) else "—"])
    rows.sort(key=lambda r: (order[r[0]], r[1], r[2]))
    head = ["controller", "alpha_hat", "V_A/V_D", "n", "success [95 % CI]",
            f"minus {REFERENCE} [paired 95 % CI]", "breach", "contact", "collision", "intrusion", "timeout",
            "median time to safe area [s]"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in r) + " |")

    print()
    per = ep.groupby([*KEYS, "strategy"], sort=False)["success"].mean().unstack("strategy")
    per = per.reindex(sorted(per.index, key=lambda k: (order[k[0]], k[1], k[2])))
    strategies = list(ep["strategy"].drop_duplicates())
    print("| controller | alpha_hat | V_A/V_D | " + " | ".join(strategies) + " |")
    print("|" + "---|" * (3 + len(strategies)))
    for key, r in per.iterrows():
        print(f"| {key[0]} | {key[1]:g} | {key[2]:g} | "
              + " | ".join(f"{r[s]:.3f}" if np.isfinite(r[s]) else "—" for s in strategies) + " |")


if __name__ == "__main__":
    main()
