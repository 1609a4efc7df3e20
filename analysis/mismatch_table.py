"""The model-mismatch findings tables of docs/findings.md, from the nine sweep directories.

    for s in speed noise delay inertia; do jaxherd sweep sweeps/mismatch_$s.toml --out runs/mismatch_$s; done
    jaxherd sweep sweeps/mismatch.toml --out runs/mismatch
    for s in "" _accel _speed _alpha; do
        jaxherd sweep sweeps/mismatch_margin$s.toml --out runs/mismatch_margin$s; done
    python analysis/mismatch_table.py runs

prints one markdown table per sweep: each cell's design, its mismatch, success with its 95 %
Wilson interval, the failure rates (breach, contact, collision, intrusion, timeout), and two
margins from the episode table: the median over episodes of the smallest attacker-defender gap
and the share of escorted episodes whose min J (the true speed ratio) went below 0.
"""

import argparse
from pathlib import Path

import pandas as pd

SWEEPS = (("mismatch_speed", ["att_speed"]), ("mismatch_noise", ["sense_sigma", "estimator"]),
          ("mismatch_delay", ["delay"]), ("mismatch_inertia", ["accel_max"]),
          ("mismatch", ["sense_sigma", "delay"]), ("mismatch_margin", ["K_p", "delay"]),
          ("mismatch_margin_accel", ["K_p", "accel_max"]), ("mismatch_margin_speed", ["K_p", "att_speed"]),
          ("mismatch_margin_alpha", ["K_p", "delay"]))
RATES = ("breach_rate", "contact_rate", "collision_rate", "intrusion_rate", "timeout_rate")


def table(cells: pd.DataFrame, episodes: pd.DataFrame, knobs: list) -> str:
    lines = ["| ᾱ_V | " + " | ".join(knobs) + " | success [95 % CI] | breach | contact | collision | "
             "intrusion | timeout | median min gap [m] | min J < 0 |", "|---" * (len(knobs) + 9) + "|"]
    escorted = episodes[episodes["escort_time"] > 0]
    gap = episodes.groupby("cell")["min_gap"].median()
    below = (escorted["min_J"] < 0).groupby(escorted["cell"]).mean()
    for _, row in cells.iterrows():
        knob = " | ".join(f"{row[k]:g}" if isinstance(row[k], float) else str(row[k]) for k in knobs)
        rates = " | ".join(f"{row[r]:.3f}" for r in RATES)
        c = row["cell"]
        lines.append(f"| {row['alpha_hat']:g} | {knob} | {row['success_rate']:.3f} "
                     f"[{row['ci_low']:.3f}, {row['ci_high']:.3f}] | {rates} | {gap[c]:.3f} | "
                     f"{below.get(c, float('nan')):.3f} |")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", help="the directory holding the sweeps' output directories")
    args = parser.parse_args()
    for name, knobs in SWEEPS:
        path = Path(args.runs) / name
        if (path / "cells.parquet").exists():
            cells = pd.read_parquet(path / "cells.parquet")
            episodes = pd.read_parquet(path / "episodes", columns=["cell", "min_gap", "min_J", "escort_time"])
            n = int(cells["n"].iloc[0])
            print(f"### {name} ({n} episodes a cell)\n\n{table(cells, episodes, knobs)}\n")


if __name__ == "__main__":
    main()
