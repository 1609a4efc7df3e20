"""Subset simulation of one stratum of a cell (docs/rare.md, "Subset simulation"): the estimate,
each level's acceptance, and the failing samples, in the form ``jaxherd rare`` writes.

    python analysis/rare_subset.py --dt 0.1 --noise --set sense_sigma=0.01 --set w_paper=0 \
        --set w_wander=1 --set beacon_speed=1.2 --set K_p=1.25 --set wander_lean=0.25 \
        --particles 500 --quantile 0.1 --repeats 10 --out runs/rare_wn_subset

Runs :func:`jaxherd.splitting.subset.estimate` on
:class:`jaxherd.splitting.episodes.LatentEpisodes` of the cell's one drawn
strategy (``--strategy``; default the cell's only one) and writes
``OUT/summary.json`` (``strata``: one row of method ``subset`` with ``p_hats``,
``p_low``, ``p_high``, ``env_steps``, ``levels``, ``stops``, read by
``analysis/rare_compare.py``; ``repeats``: each repeat's thresholds, shares,
acceptance rates, spreads and env-steps per level), ``OUT/failures.json``
(replayable: ``jaxherd rare --replay OUT/failures.json --particle I``) and
the checkpoints under ``OUT/checkpoints`` (a stopped run resumes from them).

Two switches reproduce earlier protocols beside today's, for comparisons on the
same code (docs/rare.md, "Sensing noise in z"): ``--noise-from-key`` draws the
sensing noise from the key alone, fixed along a chain (no noise blocks in z,
as before they were added), and ``--no-stuck`` lets a repeat go on past a level
of fewer than N p0 distinct samples or min(Ns, 5) root keys (as before
subset simulation's stuck rule; a level that accepted no move still stops it).
"""

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

from jaxherd import scenarios
from jaxherd.splitting import episodes, subset
from jaxherd.types import OUTCOMES, Config


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--event", default="breach")
    ap.add_argument("--strategy", default=None, help="the stratum (default: the cell's only strategy)")
    ap.add_argument("--dt", type=float, default=0.05)
    ap.add_argument("--horizon", type=int, default=None, help="default: 200 s")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--noise", action="store_true", help="sensing noise (Config.noise; --set sense_sigma=S)")
    ap.add_argument("--score", default="distance")
    ap.add_argument("--particles", type=int, default=500)
    ap.add_argument("--quantile", type=float, default=0.1)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--max-levels", type=int, default=20)
    ap.add_argument("--floor", type=float, default=1e-9)
    ap.add_argument("--stop-below", type=float, default=0.0)
    ap.add_argument("--moves", default="global", help="subset.MOVES: global, local, local_own, local_closest")
    ap.add_argument("--latent-noise", default=None, help="Config.latent_noise_law: hash, rotation or normal")
    ap.add_argument("--latent-layout", action="store_true", help="Config.latent_layout: paper layout in z")
    ap.add_argument("--key-moves", type=float, default=0.0,
                    help="the share of moves that propose a fresh key (SubsetSettings.key_moves)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cell", type=int, default=0)
    ap.add_argument("--lanes", type=int, default=64)
    ap.add_argument("--out", required=True)
    ap.add_argument("--noise-from-key", action="store_true",
                    help="no noise blocks in z: the noise fixed along a chain")
    ap.add_argument("--no-stuck", action="store_true",
                    help="without the stuck rule's distinct-sample and root-key floors")
    args = ap.parse_args()
    if args.no_stuck:
        subset.MIN_ROOTS = 1
        subset._distinct = lambda run: math.inf
    overrides = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    config = Config(dt=args.dt, horizon=args.horizon or int(round(200 / args.dt)), noise=args.noise)
    resolved = scenarios.Scenario.resolve(args.scenario, overrides, args.dt, config)
    params = resolved.params()
    drawn = [s.strategy for s in episodes.latent_strata(params, config)]
    strategy = args.strategy or (drawn[0] if len(drawn) == 1 else None)
    if strategy not in drawn:
        raise SystemExit(f"--strategy: one of {', '.join(drawn)}")
    system = episodes.LatentEpisodes(resolved.name, config, episodes.stratum_params(params, strategy),
                                     args.event, args.seed, args.cell, args.lanes, args.score,
                                     noise_in_z=not args.noise_from_key, noise_law=args.latent_noise,
                                     layout_in_z=args.latent_layout)
    settings = subset.SubsetSettings(particles=args.particles, quantile=args.quantile, repeats=args.repeats,
                                     max_levels=args.max_levels, floor=args.floor, stop_below=args.stop_below,
                                     seed=args.seed, moves=args.moves, key_moves=args.key_moves)
    out = Path(args.out)
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    start = time.time()
    combined, reps = subset.estimate(system, settings, out / "checkpoints", print, tag=f"{strategy}_")
    wall = time.time() - start
    run = dict(scenario=resolved.name, overrides=overrides, config=dataclasses.asdict(system.config),
               event=args.event, seed=args.seed, cell=args.cell, lanes=args.lanes, score=args.score,
               method="subset", settings=dataclasses.asdict(settings),
               protocol=dict(noise_from_key=args.noise_from_key, no_stuck=args.no_stuck))
    row = dict(combined, strategy=strategy, weight=1.0, method="subset")
    levels = [{k: r[k] for k in ("p_hat", "stop", "levels", "thresholds", "shares", "accept", "rho",
                                 "level_env_steps", "env_steps", "free", "moved", "distinct", "roots",
                                 "saved_env_steps", "key_accept")} for r in reps]
    failures = [dict(f, strategy=strategy, repeat=i, outcome_name=OUTCOMES[f["outcome"]])
                for i, r in enumerate(reps) for f in r["failures"]]
    (out / "summary.json").write_text(json.dumps(dict(run=run, strata=[row], repeats=levels,
                                                      wall_s=round(wall, 1), dim=system.dim), indent=1))
    (out / "failures.json").write_text(json.dumps(dict(run=run, particles=failures)))
    print(json.dumps({k: row[k] for k in ("p_hat", "p_low", "p_high", "levels", "env_steps", "stops",
                                          "accept_min")}), f"wall {wall:.0f} s")


if __name__ == "__main__":
    main()
