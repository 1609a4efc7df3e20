"""Where an extinct splitting repeat ended (docs/rare.md).

    python analysis/rare_trap.py --split runs/rare_seg200 --repeat 0 --continuations 16

Reads the last checkpoint of one repeat of a ``jaxherd rare --out DIR`` run
(one splitting stratum, the paper strategy) and prints its last levels, how
many final particles share the most common score and from which branch
periods they continue, and for one of those particles: its branch state
continued ``--continuations`` times with fresh keys (new heading draws from
there on): their scores, outcomes, periods to the end and how many distinct
paths they take.
"""

import argparse
import json
import pickle

import jax
import numpy as np

from jaxherd import scenarios
from jaxherd.splitting import episodes
from jaxherd.types import OUTCOMES, Config


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--split", required=True)
    ap.add_argument("--repeat", type=int, default=0)
    ap.add_argument("--continuations", type=int, default=16)
    args = ap.parse_args()
    run_id = json.load(open(f"{args.split}/run.json"))
    with open(f"{args.split}/checkpoints/paper_repeat{args.repeat:04d}.pkl", "rb") as f:
        run = pickle.load(f)
    score = run.path.min(axis=1)
    values, counts = np.unique(score, return_counts=True)
    common = values[np.argmax(counts)]
    last = np.round(run.thresholds[-4:], 4).tolist()
    print(f"stop {run.stop} after {run.level} levels; last levels {last}, killed {run.killed[-4:]}")
    tied = score == common
    periods, n_at = np.unique(run.base[tied], return_counts=True)
    print(f"{int(tied.sum())} of {score.size} final particles score {common:.4g}; they continue from "
          f"periods {dict(zip(periods.tolist(), n_at.tolist(), strict=True))}")
    i = int(np.flatnonzero(tied)[np.argmax(run.base[tied])])
    config = Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in run_id["config"].items()})
    resolved = scenarios.Scenario.resolve(run_id["scenario"], run_id["overrides"], config.dt)
    params = episodes.stratum_params(resolved.params(), "paper")
    system = episodes.Episodes(resolved.name, config, params, run_id["event"], run_id["seed"], run_id["cell"],
                               run_id["lanes"], run_id.get("score", "distance"))
    m = args.continuations
    states = jax.tree.map(lambda a: np.repeat(np.asarray(a)[i:i + 1], m, axis=0), run.states)
    rng = np.random.default_rng(args.repeat)
    new = rng.integers(0, 2**32, (m, 2), dtype=np.uint64).astype(np.uint32)
    keys = np.repeat(run.keys[i:i + 1], m, axis=0)
    ext = system.extend(states, keys, np.full(m, run.base[i], np.int32), new)
    x_A, x_D = np.asarray(states.x_A[0]), np.asarray(states.x_D[0])
    print(f"particle {i}: branch state at period {int(run.base[i])}, its score {score[i]:.4g}, "
          f"attacker-defender distance {np.linalg.norm(x_D - x_A, axis=1).min():.3f} m")
    outcomes = sorted({OUTCOMES[o] for o in np.asarray(ext.final.outcome)})
    ends = sorted(set(ext.steps.tolist()))
    print(f"{m} fresh-key continuations: outcomes {outcomes}, periods to the end {ends}, "
          f"distinct paths {len({ext.path[j].tobytes() for j in range(m)})}, "
          f"their scores from there {sorted(set(np.round(ext.path.min(axis=1), 4).tolist()))}")


if __name__ == "__main__":
    main()
