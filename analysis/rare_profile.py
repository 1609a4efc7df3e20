"""Where a splitting cell's wall time goes (docs/rare.md, "Where the wall time goes").

    PYTHONPATH=. python analysis/rare_profile.py --dt 0.05 --noise --set sense_sigma=0.01 \\
        --set beacon_speed=2 --particles 50 --quantile 0.5 --lanes 32 --repeats 3 --levels 8 \\
        --rounds 2 --out runs/rare_profile.json

The repeats of one cell (the breach event), run to ``--levels`` levels with a
checkpoint per level, in the ``--modes`` given, alternated ``--rounds`` times in one
process after a first run that compiles: ``sequential``, one repeat after the other
(:func:`jaxherd.splitting.ams.run_repeat` each, as a sweep ran a cell's repeats
before the lockstep), and ``lockstep`` (:func:`jaxherd.splitting.ams.run_repeats`:
each level's extensions of every repeat in one lane batch, longest expected first).
``--modes sequential`` also runs on the code of an older commit (``PYTHONPATH``),
the before of a change; ``results_sha256`` fingerprints the repeats' results (bits). Each run is timed by
parts: the roots' extension, the levels' extensions
(:meth:`jaxherd.splitting.episodes.Episodes.extend`), the checkpoint writes and the
rest (the host's bookkeeping). ``lane_periods`` counts what the lanes stepped: each
chunk of ``--lanes`` runs until its longest lane ends (whole blocks of
:data:`jaxherd.batch.BLOCK` periods), so ``env_steps / lane_periods`` is the share
of the stepped lanes that did useful work. ``compile_s``: the first run's extra time
over the mean of the timed ones. Both ways give the same bits (checked here too).
"""

import argparse
import hashlib
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from jaxherd import batch, scenarios
from jaxherd.splitting import ams, episodes
from jaxherd.types import Config


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--dt", type=float, default=0.05)
    ap.add_argument("--horizon", type=int, default=None, help="default: 200 s")
    ap.add_argument("--noise", action="store_true")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--particles", type=int, default=50)
    ap.add_argument("--quantile", type=float, default=0.5)
    ap.add_argument("--lanes", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--levels", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--modes", default="sequential,lockstep",
                    help="comma-separated: sequential, lockstep (sequential alone runs on older commits)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    overrides = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    config = Config(dt=args.dt, horizon=args.horizon or int(round(200 / args.dt)), noise=args.noise)
    resolved = scenarios.Scenario.resolve(args.scenario, overrides, args.dt, config)
    system = episodes.Episodes(resolved.name, config, resolved.params(), "breach", lanes=args.lanes)
    settings = ams.AMSSettings(particles=args.particles, quantile=args.quantile, repeats=args.repeats,
                               max_levels=args.levels, floor=0.999)
    extend, save = system.extend, ams.save_run
    log = {}

    def timed_extend(states, keys, cut, new_keys):
        t = time.perf_counter()
        ext = extend(states, keys, cut, new_keys)
        steps = np.asarray(ext.steps)
        chunks = [steps[lo:lo + args.lanes] for lo in range(0, len(steps), args.lanes)]
        log["calls"].append(dict(
            root=bool(np.all(cut == 0)), seconds=time.perf_counter() - t, env_steps=int(steps.sum()),
            lane_periods=sum(args.lanes * batch.BLOCK * -(-int(c.max()) // batch.BLOCK) for c in chunks)))
        return ext

    def timed_save(path, run):
        t = time.perf_counter()
        save(path, run)
        log["saves"].append(time.perf_counter() - t)

    system.extend, ams.save_run = timed_extend, timed_save

    def once(mode):
        log.update(calls=[], saves=[])
        with tempfile.TemporaryDirectory() as tmp:
            paths = [Path(tmp) / f"r{r}.pkl" for r in range(args.repeats)]
            t = time.perf_counter()
            if mode == "sequential":
                results = [ams.run_repeat(system, settings, r, paths[r]) for r in range(args.repeats)]
            else:
                results = ams.run_repeats(system, settings, range(args.repeats), paths)
            wall = time.perf_counter() - t
        roots = [c for c in log["calls"] if c["root"]]
        levels = [c for c in log["calls"] if not c["root"]]
        part = dict(wall_s=wall, roots_extend_s=sum(c["seconds"] for c in roots),
                    level_extend_s=sum(c["seconds"] for c in levels), extend_calls=len(log["calls"]),
                    checkpoint_s=sum(log["saves"]), checkpoints=len(log["saves"]),
                    env_steps=sum(r["env_steps"] for r in results),
                    level_env_steps=sum(c["env_steps"] for c in levels),
                    level_lane_periods=sum(c["lane_periods"] for c in levels))
        part["host_s"] = wall - part["roots_extend_s"] - part["level_extend_s"] - part["checkpoint_s"]
        part["level_useful_share"] = part["level_env_steps"] / max(part["level_lane_periods"], 1)
        part["env_steps_per_s"] = part["env_steps"] / wall
        return part, results

    modes = args.modes.split(",")
    first, ref = once(modes[0])
    runs = {m: [] for m in modes}
    for _ in range(args.rounds):
        for mode in runs:
            part, results = once(mode)
            assert results == ref, f"{mode}: other bits"
            runs[mode].append(part)
    mean = {m: {k: float(np.mean([p[k] for p in ps])) for k in ps[0]} for m, ps in runs.items()}
    bits = hashlib.sha256(json.dumps(ref, sort_keys=True, default=str).encode()).hexdigest()
    out = dict(args=vars(args), compile_s=first["wall_s"] - mean[modes[0]]["wall_s"], mean=mean, runs=runs,
               levels=[r["levels"] for r in ref], p_hats=[r["p_hat"] for r in ref], results_sha256=bits)
    if len(modes) == 2:
        out["speedup"] = mean[modes[0]]["wall_s"] / mean[modes[1]]["wall_s"]
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(json.dumps(dict(compile_s=out["compile_s"], speedup=out.get("speedup"), results_sha256=bits,
                          mean=mean), indent=1))


if __name__ == "__main__":
    main()
