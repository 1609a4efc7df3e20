"""The root particles of a splitting run beside plain Monte-Carlo on the same episodes (docs/rare.md).

    python analysis/rare_roots.py --episodes 2048 --dt 0.1 --set beacon_speed=1.975 --set K_p=1.25

Runs root episodes ``(seed, cell, 0 .. n-1)`` through the splitting program
(:class:`jaxherd.splitting.episodes.Episodes`, the breach score) and the
same episodes through :func:`jaxherd.batch.run_cell`, and prints: whether
the outcomes and lengths agree episode by episode (``run_cell`` runs the
step specialised to the cell's one strategy, whose rounding differs), the outcome shares, and
for the episodes that end by contact, how many keep a finite breach score
once their last heading segment scores +inf, and that segment's mean length.

With ``--continuations M``: each of the first ``--conditional`` roots is run
again from its reset state ``M`` times with fresh keys (new heading draws
from the first one on; the reset's draws kept), and the breaches per root are
counted: how the breach probability splits between the reset's draws, which
splitting does not re-draw, and the heading segments, which it does.
"""

import argparse
import json

import jax
import numpy as np

from jaxherd import batch, scenarios
from jaxherd.splitting import episodes
from jaxherd.types import BREACH, CONTACT, OUTCOMES, Config


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=2048)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dt", type=float, default=0.1)
    ap.add_argument("--horizon", type=int, default=2000)
    ap.add_argument("--lanes", type=int, default=64)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--continuations", type=int, default=0)
    ap.add_argument("--conditional", type=int, default=512)
    args = ap.parse_args()
    overrides = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    resolved = scenarios.Scenario.resolve("paper", overrides, args.dt)
    config = Config(dt=args.dt, horizon=args.horizon)
    params = episodes.stratum_params(resolved.params(), "paper")
    n = args.episodes
    system = episodes.Episodes(resolved.name, config, params, "breach", args.seed, 0, args.lanes)
    states, keys = system.roots(np.arange(n))
    ext = system.extend(states, keys, np.zeros(n, np.int32), keys)
    ref = batch.run_cell(resolved.name, config, resolved.params(), n, seed=args.seed, cell=0, chunk=n)
    outcome = np.asarray(ext.final.outcome)
    share = {name: int(np.sum(outcome == i)) for i, name in enumerate(OUTCOMES)}
    ref_share = {name: int(np.sum(ref["outcome"] == i)) for i, name in enumerate(OUTCOMES)}
    print("episodes with another outcome:", int(np.sum(outcome != ref["outcome"])),
          "another length:", int(np.sum(ext.final.step != ref["steps"])))
    print("roots:", share)
    print("run_cell:", ref_share)
    t = np.arange(config.horizon)[None]
    end = ext.final.step[:, None]
    inner = ext.fresh & (t < end - 1)
    seg = np.max(np.where(inner, t + 1, 0), axis=1)
    contact = np.flatnonzero(outcome == CONTACT)
    finite = np.isfinite(ext.path[contact].min(axis=1))
    print(f"contact episodes: {contact.size}; finite score without their last segment: {int(finite.sum())}; "
          f"last segment mean length {np.mean(ext.final.step[contact] - seg[contact]):.1f} periods")
    if args.continuations:
        m, r = args.continuations, min(args.conditional, n)
        idx = np.repeat(np.arange(r), m)
        rng = np.random.default_rng(args.seed)
        new = rng.integers(0, 2**32, (idx.size, 2), dtype=np.uint64).astype(np.uint32)
        again = system.extend(jax.tree.map(lambda a: np.asarray(a)[idx], states), keys[idx],
                              np.zeros(idx.size, np.int32), new)
        per_root = np.bincount(idx, weights=np.asarray(again.final.outcome) == BREACH, minlength=r)
        hist = np.bincount(per_root.astype(int), minlength=m + 1)
        print(f"{r} roots x {m} continuations: {int(per_root.sum())} breaches "
              f"(p = {per_root.sum() / idx.size:.3g}), roots with b breaches: "
              f"{dict((b, int(c)) for b, c in enumerate(hist) if c)}")


if __name__ == "__main__":
    main()
