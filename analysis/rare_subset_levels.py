"""Each level of subset-simulation runs (docs/rare.md): acceptance, threshold, share, and how many
distinct root keys and samples the last level holds (chains stuck at their seeds show as an
acceptance of 0 and few distinct samples); for runs with local moves also each level's share of
free moves (accepted without simulating), of moves accepted with a new score, distinct episodes and
root keys; for each repeat, where its last level's scores were reached: the outcomes those
episodes ended by and the median period of their closest approach (its share at the first period
of the escort: the capture's floor; at the last period: the episode ended there, by contact).

    python analysis/rare_subset_levels.py runs/rare_wn_subset runs/rare_breach/rare/cell-*

Reads the checkpoints (``DIR/checkpoints/*_repeat*.pkl``, written by ``jaxherd rare
--method subset``, a sweep's rare cells, or ``analysis/rare_subset.py``) and prints one
line per repeat, the mean periods of a level-0 sample (z i.i.d.: the plain episodes' law), how
many of level 0's plain scores (its own, and the other repeats') lie at or below each threshold
beside the repeat's probability of reaching it, and one line per level over the repeats of each directory.
"""

import argparse
import glob
import math
import pickle

import numpy as np

from jaxherd.splitting import subset
from jaxherd.types import OUTCOMES


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dirs", nargs="+")
    args = ap.parse_args()
    for d in args.dirs:
        runs = []
        for path in sorted(glob.glob(f"{d}/checkpoints/*_repeat*.pkl")):
            with open(path, "rb") as f:
                runs.append((path.rsplit("/", 1)[-1], pickle.load(f)))
        if not runs:
            continue
        print(d)
        for name, r in runs:
            hit = r.score <= 0
            p = math.exp(sum(math.log(c) for c in r.shares)) * float(hit.mean())
            first_use = getattr(r, "first_use", None)  # distinct episodes: z compared where read
            z_read = r.z if first_use is None else np.where(np.isfinite(first_use), r.z, 0.0)
            distinct = len({(int(i), z.tobytes()) for i, z in zip(r.root, z_read, strict=True)})
            print(f"  {name}: stop {r.stop or 'running'}, levels {r.level}, p_hat {p:.3g}, last level: "
                  f"{len(set(r.root.tolist()))} root keys, {distinct} distinct samples of {len(r.root)}, "
                  f"thresholds {' '.join(f'{t:.3g}' for t in r.thresholds)}, env-steps {r.env_steps:,}")
            closest = getattr(r, "closest", None)
            if closest is not None:
                ended = np.bincount(r.outcome, minlength=len(OUTCOMES))
                outcomes = ", ".join(f"{n} {OUTCOMES[i]}" for i, n in enumerate(ended) if n)
                print(f"    last level: {outcomes}; closest approach at period {np.median(closest):.0f} "
                      f"(median), at the episode's last period in {np.mean(closest == r.steps - 1):.2f}")
        level0 = sum(r.level_env_steps[0] for _, r in runs) / sum(r.roots[0] for _, r in runs)
        print(f"  level 0: {level0:.1f} periods a sample (the plain law's episode length, z i.i.d.)")
        for name, r in runs:
            if getattr(r, "plain", None) is not None:  # each threshold against level 0's plain scores,
                hits = subset._plain_hits(r)  # its own and the other repeats'
                reach = np.exp(np.cumsum(np.log(r.shares)))
                others = [o.plain for n, o in runs if n != name and getattr(o, "plain", None) is not None]
                other = np.concatenate(others) if others else np.zeros(0)
                print(f"  {name}: plain scores at or below each threshold, of its level 0's {len(r.plain)} "
                      f"and the other repeats' {len(other)}: "
                      + ", ".join(f"{h} and {int(np.sum(other <= b))} (P(reach) {q:.2g})"
                                  for h, b, q in zip(hits, r.thresholds, reach, strict=False)))
        depth = max(len(r.accept) for _, r in runs)
        for level in range(depth):
            acc = [r.accept[level] for _, r in runs if len(r.accept) > level]
            share = [r.shares[level] for _, r in runs if len(r.shares) > level]
            line = (f"  level {level + 1}: {len(acc)} repeats, acceptance min {min(acc):.2f} mean "
                    f"{np.mean(acc):.2f} max {max(acc):.2f}, share mean {np.mean(share):.3f}")
            local = [r for _, r in runs if len(getattr(r, "free", [])) > level]
            if local:
                line += (f", free {' '.join(f'{r.free[level]:.2f}' for r in local)}, moved (a new score) "
                         f"{' '.join(f'{r.moved[level]:.2f}' for r in local)}, distinct episodes "
                         f"{' '.join(str(r.distinct[level + 1]) for r in local)}, root keys "
                         f"{' '.join(str(r.roots[level + 1]) for r in local)}")
            print(line)


if __name__ == "__main__":
    main()
