"""docs/findings.md#buying-the-margin-back: where a wide formation never captures.

    python analysis/capture_stall.py --episodes 200

In sweeps/mismatch_margin_{accel,speed}.toml every episode at K_p >= 2.5 ended in the
protected area with the capture stage never complete under an attacker 1.25 x faster than
designed and under an acceleration limit of 6 m/s^2 (not 4 or 8). This prints, for K_p 2.5
(alpha_hat 0.65, the paper world, episodes ``(seed 0, cell 0, e)``) and acceleration limits
between 4 and 8 m/s^2, and for K_p 2 to 2.5 against the faster attacker, the share of
episodes whose capture completed, the outcome shares, and the median number of
pursuit-circle events (the attacker reaching the circle re-centres it and moves the targets).
"""

import argparse

import numpy as np

from jaxherd import batch, scenarios
from jaxherd.types import OUTCOMES, Config


def cell(config: Config, episodes: int, **values) -> dict:
    """Capture share, outcome shares and median pursuit events of one cell."""
    resolved = scenarios.Scenario.resolve("paper", {"alpha_hat": 0.65, **values}, config.dt, config)
    out = batch.run_cell("paper", config, resolved.params(), episodes, seed=0, cell=0, chunk=episodes)
    row = {"captured": float(np.mean(np.isfinite(out["capture_time"])))}
    row |= {name: float(np.mean(out["outcome"] == OUTCOMES.index(name)))
            for name in ("success", "breach", "intrusion", "contact", "collision")}
    row["median_pc_events"] = float(np.median(out["pc_events"]))
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200, help="episodes a cell (even: two devices)")
    args = parser.parse_args()
    cells = [(f"K_p 2.5, accel_max {a:g}", Config(inertia="accel"), dict(K_p=2.5, accel_max=a))
             for a in (4.0, 5.0, 5.5, 6.0, 6.5, 7.0, 8.0)]
    cells += [(f"K_p {k:g}, att_speed 1.25", Config(), dict(K_p=k, att_speed=1.25)) for k in (2.0, 2.25, 2.5)]
    for i, (label, config, values) in enumerate(cells):
        row = cell(config, args.episodes, **values)
        if i == 0:
            print("| cell | " + " | ".join(row) + " |\n" + "|---" * (len(row) + 1) + "|")
        print(f"| {label} | " + " | ".join(f"{v:.3f}" for v in row.values()) + " |", flush=True)

if __name__ == "__main__":
    main()
