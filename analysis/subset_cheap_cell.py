"""Subset simulation against plain Monte-Carlo on a cheap noiseless cell (docs/rare.md, "Subset simulation
on episodes"): the paper scenario at dt = 0.2 s, 400 periods, beacons at the bound, a slow attacker
(``V_A``), where breaches are 1e-2 .. 1e-3 and plain Monte-Carlo sees them.

    PYTHONPATH=$PWD python analysis/subset_cheap_cell.py 0.53 131072 500 10 [global|local]

Arguments: V_A, plain episodes (keys (2, 0, i)), N (samples per level), repeats (p0 = 0.1;
LatentEpisodes of seed 3, 64 lanes), the moves (default global). Prints one JSON line for plain
Monte-Carlo (its hits and env-steps) and one for subset simulation (the estimate, its intervals,
each repeat's acceptance rate, share of free moves, share of moves accepted with a new score,
spread rho, distinct episodes and root keys per level,
env-steps and the env-steps its free moves saved).
"""

import json
import sys
import time

import numpy as np
from scipy import stats

from jaxherd import batch, scenarios
from jaxherd.splitting import episodes, subset
from jaxherd.types import BREACH, Config


def main() -> None:
    va, n_mc, n, repeats = float(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    moves = sys.argv[5] if len(sys.argv) > 5 else "global"
    dt = 0.2
    config = Config(dt=dt, horizon=400)
    params = scenarios.Scenario.resolve("paper", dict(beacon_speed=1.0, V_A=va), dt).params()
    t0 = time.time()
    if n_mc:
        out = batch.run_cell("paper", config, params, n_mc, seed=2, cell=0, chunk=4096)
        hits = int(np.sum(out["outcome"] == BREACH))
        print(json.dumps(dict(V_A=va, mc_episodes=n_mc, hits=hits, p=hits / n_mc,
                              mc_env_steps=int(out["steps"].sum()), wall=time.time() - t0)), flush=True)
    t0 = time.time()
    system = episodes.LatentEpisodes("paper", config, params, "breach", seed=3, lanes=64)
    settings = subset.SubsetSettings(particles=n, quantile=0.1, repeats=repeats, seed=3, moves=moves)
    comb, reps = subset.estimate(system, settings)
    keys = ("p_hat", "p_low", "p_high", "asym_low", "asym_high", "levels", "env_steps", "stops", "accept_min",
            "p_hats", "saved_env_steps")
    ph = np.array(comb["p_hats"])  # the t interval alone (p_high is lifted to a stuck repeat's reach bound)
    half = float(stats.t.ppf(0.975, repeats - 1) * ph.std(ddof=1) / np.sqrt(repeats))
    print(json.dumps(dict(V_A=va, N=n, R=repeats, dim=system.dim, **{k: comb[k] for k in keys},
                          t_low=max(0.0, ph.mean() - half), t_high=ph.mean() + half,
                          moves=moves, accept=[r["accept"] for r in reps], free=[r["free"] for r in reps],
                          moved=[r["moved"] for r in reps], rho=[r["rho"] for r in reps],
                          distinct=[r["distinct"] for r in reps], roots=[r["roots"] for r in reps],
                          stop=[r["stop"] for r in reps], wall=time.time() - t0)), flush=True)


if __name__ == "__main__":
    main()
