"""The table of ``analysis/rare_profile.py`` runs (docs/rare.md, "Where the wall time goes").

    python analysis/rare_profile_table.py runs/prof_x_before.json runs/prof_x_after.json \\
        runs/prof_y_before.json runs/prof_y_after.json
"""

import argparse
import json


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    args = ap.parse_args()
    print("| run | way | wall s | roots' extension s | levels' extension s | checkpoints s (writes) | host s "
          "| lane-periods of the levels | useful share | env-steps/s | compile s | results (sha256) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for path in args.runs:
        run = json.load(open(path))
        for mode, m in run["mean"].items():
            print(f"| {path} | {mode} | {m['wall_s']:.2f} | {m['roots_extend_s']:.2f} "
                  f"| {m['level_extend_s']:.2f} | {m['checkpoint_s']:.2f} ({m['checkpoints']:.0f}) "
                  f"| {m['host_s']:.2f} | {m['level_lane_periods']:,.0f} | {m['level_useful_share']:.2f} "
                  f"| {m['env_steps_per_s']:,.0f} | {run['compile_s']:.0f} | {run['results_sha256'][:12]} |")


if __name__ == "__main__":
    main()
