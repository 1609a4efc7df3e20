"""Global against local moves of subset simulation on the cheap noiseless cell (docs/rare.md, "Local
moves"): the JSON lines of ``analysis/subset_cheap_cell.py`` side by side with plain Monte-Carlo.

    PYTHONPATH=$PWD python analysis/subset_cheap_cell.py 0.53 131072 500 10 local > runs/cheap_mc.json
    PYTHONPATH=$PWD python analysis/subset_cheap_cell.py 0.53 0 500 30 global > runs/cheap_global.json
    PYTHONPATH=$PWD python analysis/subset_cheap_cell.py 0.53 0 500 30 local > runs/cheap_local.json
    python analysis/subset_moves.py runs/cheap_mc.json runs/cheap_global.json runs/cheap_local.json

The first file's plain line gives p and the plain episode's mean length; for each subset line it
prints the mean, the t interval of its repeats and its z against plain, how the repeats stopped,
each level's acceptance (mean over repeats, of the moves simulated), share of free moves, distinct
episodes and root keys, the env-steps, and the plain env-steps that reach the repeats' relative
variance over subset's (above 1: subset is cheaper at equal relative error).
"""

import json
import sys
from collections import Counter

import numpy as np


def lines(path):
    return [json.loads(x) for x in open(path).read().splitlines() if x.strip()]


def main():
    plain = next(d for d in lines(sys.argv[1]) if "mc_episodes" in d)
    p, length = plain["p"], plain["mc_env_steps"] / plain["mc_episodes"]
    sd_p = np.sqrt(p * (1 - p) / plain["mc_episodes"])
    print(f"plain: {plain['hits']} / {plain['mc_episodes']} = {p:.4g} (sd {sd_p:.2g}), "
          f"{length:.1f} periods an episode")
    for path in sys.argv[2:]:
        for d in lines(path):
            if "p_hats" not in d:
                continue
            ph = np.array(d["p_hats"])
            mean, se = ph.mean(), ph.std(ddof=1) / np.sqrt(len(ph))
            rel = (se / mean) ** 2
            plain_steps = (1 - p) / (p * rel) * length  # plain episodes to that relative variance (env-steps)
            depth = max(len(a) for a in d["accept"])
            z = (mean - p) / np.hypot(se, sd_p)
            print(f"{d['moves']}: N {d['N']}, R {d['R']}: mean {mean:.4g}, t {d['t_low']:.3g} .. "
                  f"{d['t_high']:.3g}, z {z:+.2f}; stops {dict(Counter(d['stop']))}; "
                  f"levels {d['levels']:.2f}")
            print(f"  per level: acceptance {_per_level(d['accept'], depth)}; free "
                  f"{_per_level(d['free'], depth)}; moved {_per_level(d.get('moved', []), depth)}; rho "
                  f"{_per_level(d.get('rho', []), depth)}; distinct episodes "
                  f"{_per_level(d['distinct'], depth, 1, '{:.0f}')}; root keys "
                  f"{_per_level(d['roots'], depth, 1)}")
            print(f"  env-steps {d['env_steps']:,} (free moves saved {d['saved_env_steps']:,}); relative "
                  f"variance of the mean {rel:.3g}; plain / subset env-steps at equal relative error "
                  f"{plain_steps / d['env_steps']:.2f}; wall {d['wall']:.0f} s")


def _per_level(rows, depth, offset=0, fmt="{:.2f}"):
    """Each level's mean over the repeats that reached it (``offset``: level 0 is row entry 0)."""
    if not rows:
        return "-"
    return ", ".join(fmt.format(np.mean([r[k + offset] for r in rows if len(r) > k + offset]))
                     for k in range(depth))


if __name__ == "__main__":
    main()
