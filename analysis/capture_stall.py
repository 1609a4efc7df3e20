"""docs/findings.md#buying-the-margin-back: where a wide formation never captures.

    python analysis/capture_stall.py --episodes 200
    python analysis/capture_stall.py --trace 2.25 --att-speed 1.25    # one stalled capture, every 0.25 s

In sweeps/mismatch_margin_{accel,speed}.toml every episode at K_p >= 2.5 ended in the
protected area with the capture stage never complete under an attacker 1.25 x faster than
designed and under an acceleration limit of 6 m/s^2 (not 4 or 8). This prints, for K_p 2.5
(alpha_hat 0.65, the paper world, episodes ``(seed 0, cell 0, e)``) and acceleration limits
between 4 and 8 m/s^2, and for K_p 2 to 2.5 against the faster attacker, the share of
episodes whose capture completed, the outcome shares, and the median number of
pursuit-circle events (the attacker reaching the circle re-centres it and moves the targets).
``--trace K_p`` prints episode (0, 0, 0) at that K_p along its capture stage: the attacker's
distance from the pursuit-circle centre, each defender's from its target and the capture test.
"""

import argparse

import jax.numpy as jnp
import numpy as np

from jaxherd import batch, capture, design, geometry, scenarios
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


def trace(K_p: float, att_speed: float, accel_max: float | None, every: int = 5):
    """Episode (0, 0, 0) along its capture stage, one line every ``every`` periods."""
    config = Config(inertia="accel") if accel_max else Config()
    extra = {"accel_max": accel_max} if accel_max else {}
    res = batch.simulate("paper", 0, 0, 0, config=config, record=True, alpha_hat=0.65, K_p=K_p,
                         att_speed=att_speed, **extra)
    print(f"outcome {res.summary['outcome_name']}, pursuit events {res.summary['pc_events']}")
    f, p = res.frames, res.params
    dsn = design.design(p.alpha_hat, p.K_p, p.eps_P, p.V_A, p.V_D, config.N)
    for k in range(0, int(np.asarray(f.alive).sum()), every):
        if int(f.stage[k]) != 0:
            break
        r_pc, slot, x_A, x_D = f.ctrl.r_pc[k], f.ctrl.slot[k], f.x_A[k], f.x_D[k]
        targets = geometry.formation_targets(r_pc, dsn.eps_D, config.N)[slot]
        gap = np.linalg.norm(np.asarray(x_D - targets), axis=1)
        done = bool(capture.capture_complete(x_A, x_D, slot, r_pc, dsn.eps_D, dsn.eps_B, p, config.N))
        nearest = float(jnp.min(jnp.linalg.norm(x_D - x_A, axis=1)))
        print(f"t {k * config.dt:6.2f} s  |x_A - r_pc| {float(jnp.linalg.norm(x_A - r_pc)):.2f} m  "
              f"defender to target {np.array2string(gap, precision=2)} m  nearest defender {nearest:.2f} m  "
              f"capture test {done}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200, help="episodes a cell (even: two devices)")
    parser.add_argument("--trace", type=float, metavar="K_P", help="trace one episode at this K_p instead")
    parser.add_argument("--att-speed", type=float, default=1.0, help="with --trace")
    parser.add_argument("--accel-max", type=float, help="with --trace: the acceleration limit [m/s^2]")
    args = parser.parse_args()
    if args.trace is not None:
        trace(args.trace, args.att_speed, args.accel_max)
        return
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
