"""The breach probability against the beacon speed by plain Monte-Carlo (docs/rare.md).

    for v in 1.9 1.95 2.0 2.05 2.1; do python analysis/rare_plain_mc.py --episodes 32768 \\
        --out runs/rare_curve_$v.json --dt 0.1 --set beacon_speed=$v --set K_p=1.25; done
    python analysis/rare_curve.py runs/rare_curve_*.json runs/rare_mc.json --plot docs/figures/rare_curve.png

Reads runs of ``analysis/rare_plain_mc.py`` (one beacon speed each) and prints,
per speed: episodes, breaches, the breach probability with its Wilson 95 %
interval, the contact share and the env-steps; ``--plot`` draws the
probability with its interval on a log axis (0 breaches: the upper bound).
"""

import argparse
import json

import numpy as np

from jaxherd.stats import wilson_interval


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--plot", default=None)
    args = ap.parse_args()
    rows = []
    for path in args.runs:
        run = json.load(open(path))
        n, hits = run["episodes"], run["counts"]["breach"]
        low, high = wilson_interval(hits, n)
        rows.append((run["overrides"]["beacon_speed"], n, hits, hits / n, float(low), float(high),
                     run["counts"]["contact"] / n, run["env_steps"], run["dt"]))
    rows.sort()
    print("| beacon speed / bound | episodes | breaches | p | 95 % (Wilson) | contact share | env-steps |")
    print("|---|---|---|---|---|---|---|")
    for v, n, hits, p, low, high, contact, steps, _ in rows:
        print(f"| {v:g} | {n:,} | {hits} | {p:.2e} | {low:.1e} .. {high:.1e} | {contact:.3f} "
              f"| {steps / 1e6:.1f} M |")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        v, p, low, high = (np.array([r[i] for r in rows]) for i in (0, 3, 4, 5))
        fig, ax = plt.subplots(figsize=(5, 3.4))
        seen = p > 0
        ax.errorbar(v[seen], p[seen], yerr=[p[seen] - low[seen], high[seen] - p[seen]], fmt="o-", capsize=3,
                    label=f"breach probability (dt = {rows[0][8]:g} s)")
        ax.plot(v[~seen], high[~seen], "v", color="C0", label="0 breaches: 95 % upper bound")
        ax.set_yscale("log")
        ax.set_xlabel("beacon speed / Theorem-3 bound")
        ax.set_ylabel("P(breach)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)


if __name__ == "__main__":
    main()
