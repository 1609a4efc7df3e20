"""Splitting beside plain Monte-Carlo on one cell (docs/rare.md).

    python analysis/rare_compare.py --mc runs/rare_mc.json --split runs/rare_cell2

``--mc`` takes one or more plain runs of the same cell with different seeds
(their counts and env-steps pooled); ``--plain HITS EPISODES ENV_STEPS`` a
plain run's counts instead (as docs/rare.md quotes them). ``--groups G`` also splits the repeats
into G consecutive groups, each an independent estimate: its mean, its
Student's t 95 % interval (as ``jaxherd rare``'s, from the group's repeats)
and whether it covers the plain estimate. ``--split A B ...`` pools the repeats of
several runs of the same cell with different seeds (the pooled interval: Student's t of
all their repeats).

Reads the plain run of ``analysis/rare_plain_mc.py`` and the summary of a
``jaxherd rare --out DIR`` run of the same cell and event (one splitting
stratum), or of ``analysis/rare_subset.py --out DIR`` (one subset stratum;
then also each repeat's acceptance rate per level), and prints: the plain
estimate with its Wilson 95 % interval, the splitting estimate with its
interval, whether that interval covers the plain estimate, and the env-steps
each spends for the same relative error: plain ``S (1 - p) / p`` per unit of
1 / e^2 (``S`` env-steps per episode), splitting ``C Var(p_hat) / p^2``
(``C`` env-steps per repeat, the variance that of its repeats), both at the
plain ``p``; and splitting's with its mean squared error about the plain
``p`` instead of its variance (what counts where its mean is off); and the
variance ratio again at splitting's own mean
(``plain_over_splitting_at_split_p``: the ratio is proportional to the ``p``
it is evaluated at, which matters where the plain count is small). From the
checkpoints: the most particles one level killed in each repeat, and how
many final particles of the extinct repeats were branched at the end of a
parent that had ended by contact (their branch state has ended so). ``z``:
the splitting mean less the plain estimate over their combined standard
error (the repeats' and the binomial's), whether the two disagree beyond
their own noise where an interval misses the other's point.
"""

import argparse
import glob
import json
import pickle

import numpy as np

from jaxherd.stats import wilson_interval
from jaxherd.types import OUTCOMES


def _pooled(runs: list) -> dict:
    """Plain runs of one cell (different seeds) as one: counts, episodes, env-steps, wall summed."""
    if len({run["seed"] for run in runs}) < len(runs):
        raise SystemExit("--mc: the plain runs must have different seeds")
    summed = ("seed", "counts", "episodes", "env_steps", "wall_s")
    first = {k: v for k, v in runs[0].items() if k not in summed}
    for run in runs[1:]:
        if {k: run[k] for k in first} != first:
            raise SystemExit("--mc: the plain runs are of different cells")
    out = dict(first, seeds=[run["seed"] for run in runs])
    for key in ("episodes", "env_steps", "wall_s"):
        out[key] = sum(run[key] for run in runs)
    out["counts"] = {k: sum(run["counts"][k] for run in runs) for k in runs[0]["counts"]}
    return out


def _group(p_hats, p) -> dict:
    """A group of repeats as one estimate: mean, t 95 % interval, whether it covers ``p``."""
    from scipy import stats

    mean = float(p_hats.mean())
    half = float(stats.t.ppf(0.975, len(p_hats) - 1) * p_hats.std(ddof=1) / np.sqrt(len(p_hats)))
    low, high = max(0.0, mean - half), mean + half
    return dict(repeats=len(p_hats), p=mean, low=low, high=high, covers=low <= p <= high,
                reached=int(np.sum(p_hats > 0)))


def _pooled_split(dirs: list) -> tuple[dict, list]:
    """Splitting runs of one cell (different seeds) as one stratum row: their repeats pooled,
    the t 95 % interval of all of them; and their summaries' per-repeat records."""
    summaries = [json.load(open(f"{d}/summary.json")) for d in dirs]
    rows = [next(r for r in s["strata"] if r["method"] in ("splitting", "subset")) for s in summaries]
    if len(rows) == 1:
        return rows[0], summaries[0].get("repeats", [])
    if len({s["run"]["seed"] for s in summaries}) < len(rows):
        raise SystemExit("--split: the runs must have different seeds")
    p_hats = np.concatenate([r["p_hats"] for r in rows])
    group = _group(p_hats, 0.0)
    row = dict(method=rows[0]["method"], p_hats=p_hats.tolist(), p_hat=group["p"], p_low=group["low"],
               p_high=group["high"], env_steps=sum(r["env_steps"] for r in rows),
               levels=float(np.mean([r["levels"] for r in rows])),
               stops=sorted({s for r in rows for s in r["stops"]}))
    return row, [rep for s in summaries for rep in s.get("repeats", [])]


def _ratio_at(p, per_episode, per_repeat, p_hats):
    """Plain over splitting env-steps at equal relative error, both at probability ``p``."""
    return per_episode * (1 - p) / p / (per_repeat * p_hats.var(ddof=1) / p**2)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mc", nargs="+", default=[])
    ap.add_argument("--plain", nargs=3, type=float, metavar=("HITS", "EPISODES", "ENV_STEPS"),
                    help="a plain run's counts instead of --mc files (as docs/rare.md quotes them)")
    ap.add_argument("--split", nargs="+", required=True)
    ap.add_argument("--event", default="breach")
    ap.add_argument("--groups", type=int, default=0, help="independent groups of the repeats to check")
    args = ap.parse_args()
    if bool(args.mc) == bool(args.plain):
        raise SystemExit("give --mc FILE ... or --plain HITS EPISODES ENV_STEPS")
    if args.plain:
        hits, n, steps = (int(v) for v in args.plain)
        mc = dict(counts={args.event: hits}, episodes=n, env_steps=steps, wall_s=float("nan"))
    else:
        mc = _pooled([json.load(open(path)) for path in args.mc])
    hits, n = mc["counts"][args.event], mc["episodes"]
    p = hits / n
    low, high = wilson_interval(hits, n)
    row, repeats = _pooled_split(args.split)
    p_hats = np.array(row["p_hats"])
    per_repeat = row["env_steps"] / len(p_hats)
    mc_work = mc["env_steps"] / n * (1 - p) / p
    split_work = per_repeat * p_hats.var(ddof=1) / p**2
    split_work_mse = per_repeat * float(np.mean((p_hats - p) ** 2)) / p**2
    out = dict(plain=dict(p=p, low=float(low), high=float(high), hits=hits, episodes=n,
                          env_steps=mc["env_steps"], env_steps_per_episode=mc["env_steps"] / n,
                          wall_s=mc["wall_s"]),
               splitting=dict(p=row["p_hat"], low=row["p_low"], high=row["p_high"], repeats=len(p_hats),
                              reached=int(np.sum(p_hats > 0)), env_steps=row["env_steps"],
                              env_steps_per_repeat=per_repeat, levels=row["levels"], stops=row["stops"]),
               covers=row["p_low"] <= p <= row["p_high"],
               z=float((p_hats.mean() - p) / np.sqrt(p_hats.var(ddof=1) / len(p_hats) + p * (1 - p) / n)),
               work_plain=mc_work, work_splitting=split_work, plain_over_splitting=mc_work / split_work,
               work_splitting_mse=split_work_mse, plain_over_splitting_mse=mc_work / split_work_mse,
               plain_over_splitting_at_split_p=_ratio_at(float(p_hats.mean()), mc["env_steps"] / n,
                                                         per_repeat, p_hats))
    largest, dead_copies, extinct_particles = [], 0, 0
    ams_runs = [] if row["method"] == "subset" else \
        sorted(path for d in args.split for path in glob.glob(f"{d}/checkpoints/*_repeat*.pkl"))
    for path in ams_runs:
        with open(path, "rb") as f:
            run = pickle.load(f)
        largest.append(max(run.killed, default=0))
        if run.stop == "extinct":
            extinct_particles += len(run.root)
            dead_copies += int(np.sum(np.asarray(run.states.outcome) == OUTCOMES.index("contact")))
    out.update(largest_kill=largest, extinct_particles=extinct_particles, branched_at_a_contact=dead_copies)
    if row["method"] == "subset":  # each level's acceptance rate, over the repeats
        out["accept_per_level"] = [r["accept"] for r in repeats]
    if args.groups:
        out["groups"] = [_group(g, p) for g in np.array_split(p_hats, args.groups)]
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
