"""Throughput of the jitted, vmapped rollout against the plain-NumPy baseline.

Run from the repository root::

    python benchmarks/throughput.py --quick          # < 2 minutes
    python benchmarks/throughput.py                  # the full table
    python benchmarks/throughput.py --devices 1      # one XLA host device
    python benchmarks/throughput.py --scaling        # only the N and M rows

Writes a markdown table to stdout and ``--json`` (default
``benchmarks/results.json``). "Alive env-steps" count only the control periods
of episodes still running; compile time is reported apart. A row's ns per
defender-step is its time over alive env-steps times N: wall time, and the
process CPU time of both devices' threads (which a shared machine's other jobs
disturb less).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time


def _parse():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="a small subset (< 2 minutes)")
    p.add_argument("--scaling", action="store_true",
                   help="only the rows of N = 3, 4, 5, 6, 8 and M = 4, 8, 16 (and nothing else)")
    p.add_argument("--scaling-batch", type=int, default=4096, help="episodes of each N and M row")
    p.add_argument("--devices", type=int, default=2, help="XLA host devices (default 2: one per core)")
    p.add_argument("--json", default="benchmarks/results.json")
    p.add_argument("--baseline-episodes", type=int, default=2)
    return p.parse_args()


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None:
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + f" --xla_force_host_platform_device_count={ARGS.devices}")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from profile_step import kernel_profile  # noqa: E402  (benchmarks/ is the script's directory)

from jaxherd import batch, controllers, reference, scenarios, sim  # noqa: E402
from jaxherd.types import ESCORT, Config, make_params  # noqa: E402


def keys_for(n, seed=0):
    return batch.episode_keys(seed, 0, np.arange(n))


def rollout_rate(n_batch, config, scenario, reps=1):
    """Alive env-steps/s of ``run_batch`` (compile excluded), compile time, horizon used."""
    params = batch.broadcast_params(scenarios.scenario_params(scenario), n_batch)
    keys = keys_for(n_batch)
    t0 = time.perf_counter()
    compiled = batch.run_batch.lower(keys, config, params, scenario).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(keys, params))
    best, best_cpu = np.inf, np.inf
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        out = jax.block_until_ready(compiled(keys, params))
        best, best_cpu = min(best, time.perf_counter() - t0), min(best_cpu, time.process_time() - c0)
    alive = int(np.asarray(out.steps).sum())
    general = (config.strategies, config.obstacle_kinds) == (Config().strategies, Config().obstacle_kinds)
    step = "general" if general else "specialised"
    return dict(batch=n_batch, N=config.N, M=config.M, scenario=scenario, step=step,
                controller=controllers.alias_of(config.controller),
                alive_steps_per_s=alive / best, seconds=best, cpu_seconds=best_cpu, compile_s=compile_s,
                ns_per_defender_step=1e9 * best / (alive * config.N),
                cpu_ns_per_defender_step=1e9 * best_cpu / (alive * config.N),
                mean_steps=alive / n_batch,
                success=float(np.mean(np.asarray(out.outcome) == 0)))


def stage_costs(n_batch, config, periods=100):
    """Nanoseconds per env-step of a capture-stage and of an escort-stage step.

    Jitted and vmapped in lanes of ``batch.CPU_LANES`` episodes (``lax.map``
    over them), as ``run_batch`` steps them, on one device.
    """
    p = make_params()
    lanes = batch.CPU_LANES
    keys = keys_for(n_batch).reshape(-1, lanes)
    states = jax.vmap(jax.vmap(lambda k: scenarios.paper_state(k, config, p)))(keys)

    def advancer(escort_only):
        vstep = jax.vmap(lambda k, s: sim.step(k, s, config, p, escort_only=escort_only))
        return jax.jit(lambda s: jax.lax.map(
            lambda ks: jax.lax.fori_loop(0, periods, lambda _, s: vstep(ks[0], s), ks[1]), (keys, s)))

    def timed(advance, s):
        t0 = time.perf_counter()
        out = jax.block_until_ready(advance(s))
        return out, (time.perf_counter() - t0) / (periods * n_batch) * 1e9

    full, escort_only = advancer(False), advancer(True)
    after, _ = timed(full, states)  # compile; periods 0..99 are all capture (capture ends near 121)
    _, capture = timed(full, states)
    escort_states = jax.block_until_ready(full(full(after)))  # to period 300
    timed(escort_only, escort_states)  # compile
    _, escort = timed(escort_only, escort_states)  # 300..399: escort, as run_batch steps it
    assert bool(jnp.all(escort_states.stage == ESCORT) | ~jnp.all(escort_states.alive))
    return dict(batch=n_batch, capture_step_ns=capture, escort_step_ns=escort)


def lane_periods(steps, lanes, block):
    """Control periods the lanes of :func:`jaxherd.batch.run_batch` compute for one
    device's episodes of these lengths (the lane queue, replayed in Python)."""
    steps = list(steps)
    lane_ep = list(range(min(lanes, len(steps)))) + [None] * max(0, lanes - len(steps))
    elapsed = [0] * lanes
    nxt, blocks = len([e for e in lane_ep if e is not None]), 0
    while any(e is not None for e in lane_ep):
        blocks += 1
        for i, e in enumerate(lane_ep):
            if e is None:
                continue
            elapsed[i] += block
            if elapsed[i] >= steps[e]:
                lane_ep[i], elapsed[i] = (nxt, 0) if nxt < len(steps) else (None, 0)
                nxt += nxt < len(steps)
    return blocks * block * lanes


def early_exit_saving(config, n_batch=4096):
    """Share of the horizon's env-steps that early exit does not compute (paper scenario).

    ``run_batch`` runs each device's episodes through two lane queues, the
    capture stage's periods and then the escort stage's.
    """
    out = batch.run_batch(keys_for(n_batch), config, batch.broadcast_params(make_params(), n_batch))
    steps = np.asarray(out.steps)
    escort = np.rint(np.asarray(out.escort_time) / config.dt).astype(int)
    computed = sum(lane_periods(part, batch.CPU_LANES, batch.BLOCK)
                   for shard in np.array_split(np.stack([steps - escort, escort], axis=1), jax.device_count())
                   for part in shard.T)
    return dict(alive_fraction=float(steps.sum() / computed),
                horizon_saved=float(1 - computed / (steps.size * config.horizon)))


SWEEP_SPEC = """[sweep]
name = "bench"
episodes_per_cell = 4096
seed = 0
scenario = "paper"

[axes]
alpha_hat = [0.6, 0.65]
"""


def sweep_command_rate():
    """Alive env-steps/s of a whole ``jaxherd sweep`` command on a 2 x 4,096-episode spec.

    Wall time of the subprocess: interpreter and JAX start-up, compile,
    simulation and parquet writing included. Run twice on a fresh persistent
    compilation cache: cold (compiles and fills it), then warm (loads the
    executable, as any later sweep of the same shapes does).
    """
    import pandas as pd

    with tempfile.TemporaryDirectory() as tmp:
        spec = os.path.join(tmp, "bench.toml")
        with open(spec, "w") as fh:
            fh.write(SWEEP_SPEC)
        env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={ARGS.devices}",
                   JAX_COMPILATION_CACHE_DIR=os.path.join(tmp, "cache"))
        result = dict(episodes=2 * 4096)
        for run in ("cold", "warm"):
            out = os.path.join(tmp, run)
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "jaxherd.cli", "sweep", spec, "--out", out, "--quiet",
                            "--chunk-size", "4096"], check=True, env=env, stdout=subprocess.DEVNULL)
            wall = time.perf_counter() - t0
            steps = int(pd.read_parquet(os.path.join(out, "episodes"), columns=["steps"])["steps"].sum())
            result[run] = dict(wall_s=wall, alive_steps_per_s=steps / wall)
    return result


SCALING = tuple(("paper", n, 8) for n in (3, 4, 5, 6, 8)) + tuple(("random", 3, m) for m in (4, 8, 16)) + (
    ("paper", 3, 16),)
"""The (scenario, N, M) rows of the cost's growth with N and M (the paper world needs
M >= 6, so the M = 4 row and its M = 8, 16 neighbours are the random world's)."""


def scaling_rows():
    """The :data:`SCALING` rows, ``--scaling-batch`` episodes each; each printed to stderr as it ends."""
    rows = []
    for scenario, n, m in SCALING:
        rows.append(rollout_rate(ARGS.scaling_batch, Config(N=n, M=m), scenario))
        print(scaling_markdown(rows).splitlines()[-1], file=sys.stderr, flush=True)
    return rows


def scaling_markdown(rows):
    lines = ["| scenario | N | M | batch | alive env-steps/s | ns per defender-step (wall) | "
             "CPU ns per defender-step | vs N = 3, M = 8 (CPU) | compile [s] | success |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    base = {r["scenario"]: r for r in rows if (r["N"], r["M"]) == (3, 8)}
    for r in rows:
        ref = base.get(r["scenario"])
        ratio = f"{r['cpu_ns_per_defender_step'] / ref['cpu_ns_per_defender_step']:.2f}" if ref else ""
        lines.append(f"| {r['scenario']} | {r['N']} | {r['M']} | {r['batch']} | "
                     f"{r['alive_steps_per_s'] / 1e6:.3f} M | "
                     f"{r['ns_per_defender_step']:.0f} | {r['cpu_ns_per_defender_step']:.0f} | {ratio} | "
                     f"{r['compile_s']:.1f} | {r['success']:.3f} |")
    return "\n".join(lines)


def main():
    quick = ARGS.quick
    if ARGS.scaling:
        rows = scaling_rows()
        with open(ARGS.json, "w") as fh:
            json.dump(dict(machine=dict(platform=platform.platform(), cpus=os.cpu_count(),
                                        devices=[str(d) for d in jax.devices()], jax=jax.__version__),
                           scaling=rows), fh, indent=2)
        print(scaling_markdown(rows))
        return
    rows = []
    batches = (64, 4096) if quick else (1, 64, 1024, 4096, 16384)
    for b in batches:
        rows.append(rollout_rate(b, Config(), "paper"))
        print(f"  batch {b}: {rows[-1]['alive_steps_per_s'] / 1e6:.3f} M alive env-steps/s", file=sys.stderr)
    # The step specialised to the paper scenario's one strategy and two obstacle kinds.
    special = batch.specialised_config(Config(), "paper", scenarios.scenario_params("paper").weights)
    rows.append(rollout_rate(4096, special, "paper"))
    scaling = [] if quick else scaling_rows()
    for name in controllers.names():  # every other registered controller, on the reference row's shape
        if name != "dual_stage":
            rows.append(rollout_rate(4096, Config(controller=name), "paper"))
    stages = [stage_costs(4096, Config())]
    if not quick:
        stages.append(stage_costs(16384, Config()))
    base = numpy_baseline(Config(), ARGS.baseline_episodes)
    saving = early_exit_saving(Config())
    sweep_row = sweep_command_rate()
    kernels, kernel_us, kernel_count = kernel_profile()
    ref_row = reference_row(rows)
    result = dict(scaling=scaling,
        machine=dict(platform=platform.platform(), processor=platform.processor(),
                     cpus=os.cpu_count(), devices=[str(d) for d in jax.devices()],
                     jax=jax.__version__, numpy=np.__version__),
        rollouts=rows, stage_costs=stages, numpy_baseline_steps_per_s=base,
        ratio_vs_numpy=ref_row["alive_steps_per_s"] / base, early_exit=saving, sweep_command=sweep_row,
        kernel_profile=dict(kernels=kernel_count, us_per_period=kernel_us,
                            top=[dict(kernel=k, us_per_period=us, computes=op)
                                 for k, us, _, op in kernels[:8]]),
        peak_rss_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    )
    with open(ARGS.json, "w") as fh:
        json.dump(result, fh, indent=2)
    print(markdown(result))


def numpy_baseline(config, n):
    """Env-steps/s of :mod:`jaxherd.reference` on the same episodes, one at a time."""
    p = make_params()
    keys = keys_for(n)
    total, seconds = 0, 0.0
    for i in range(n):
        state = reference.state_from_jax(scenarios.paper_state(keys[i], config, p))
        words = np.asarray(jax.random.key_data(keys[i]))
        t0 = time.perf_counter()
        final, _ = reference.rollout(words, state, config, p, config.horizon)
        seconds += time.perf_counter() - t0
        total += int(final["step"])
    return total / seconds


def reference_row(rows):
    """The row the targets are for: paper, N = 3, M = 8, batch 4,096, the general step."""
    return next(x for x in rows if (x["batch"], x["N"], x["M"], x["step"], x["controller"])
                == (4096, 3, 8, "general", "dual_stage"))


def markdown(r):
    lines = ["| controller | scenario | N | M | batch | step | alive env-steps/s | compile [s] | mean steps "
             "| success |", "|---|---|---|---|---|---|---|---|---|---|"]
    for x in r["rollouts"]:
        lines.append(f"| {x['controller']} | {x['scenario']} | {x['N']} | {x['M']} | {x['batch']} | "
                     f"{x['step']} | "
                     f"{x['alive_steps_per_s'] / 1e6:.3f} M | {x['compile_s']:.1f} | "
                     f"{x['mean_steps']:.0f} | {x['success']:.3f} |")
    if r["scaling"]:
        lines += ["", scaling_markdown(r["scaling"])]
    lines.append("")
    for s in r["stage_costs"]:
        lines.append(f"- batch {s['batch']}: capture-stage step {s['capture_step_ns']:.0f} ns, "
                     f"escort-stage step {s['escort_step_ns']:.0f} ns per env-step")
    lines.append(f"- NumPy baseline (jaxherd.reference, one episode at a time): "
                 f"{r['numpy_baseline_steps_per_s']:.0f} env-steps/s; JAX at batch 4,096 is "
                 f"{r['ratio_vs_numpy']:.0f}x that")
    w = r["sweep_command"]
    for run in ("cold", "warm"):
        lines.append(f"- whole `jaxherd sweep` command, {w['episodes']} episodes, {run} compilation cache: "
                     f"{w[run]['wall_s']:.1f} s wall, {w[run]['alive_steps_per_s'] / 1e6:.3f} M alive "
                     "env-steps/s (start-up, compile or cache load, parquet included)")
    e = r["early_exit"]
    lines.append(f"- early exit: {100 * e['horizon_saved']:.0f} % of the horizon not computed; "
                 f"{100 * e['alive_fraction']:.0f} % of computed env-steps are alive")
    lines.append(f"- peak RSS {r['peak_rss_mib']:.0f} MiB; devices: {len(r['machine']['devices'])}, "
                 f"{r['machine']['cpus']} CPUs, {r['machine']['processor'] or r['machine']['platform']}")
    k = r["kernel_profile"]
    lines += ["", f"Escort-only step, one 64-lane block on one device: {k['kernels']} fused kernels, "
              f"{k['us_per_period']:.0f} us per period (`python benchmarks/profile_step.py`); "
              "the slowest:", "",
              "| kernel | us per period | computes |", "|---|---|---|"]
    lines += [f"| {t['kernel']} | {t['us_per_period']:.1f} | {t['computes']} |" for t in k["top"]]
    ref = reference_row(r["rollouts"])
    targets = [
        ("rollout >= 3 M alive env-steps/s", f"{ref['alive_steps_per_s'] / 1e6:.2f} M",
         ref["alive_steps_per_s"] >= 3e6),
        ("whole `jaxherd sweep` >= 1 M (cold / warm cache)",
         f"{w['cold']['alive_steps_per_s'] / 1e6:.2f} / {w['warm']['alive_steps_per_s'] / 1e6:.2f} M",
         w["cold"]["alive_steps_per_s"] >= 1e6),
        (">= 2,000x the NumPy baseline", f"{r['ratio_vs_numpy']:.0f}x", r["ratio_vs_numpy"] >= 2000),
        ("compile <= 10 s", f"{ref['compile_s']:.1f} s", ref["compile_s"] <= 10),
    ]
    lines += ["", "| target (paper, N = 3, M = 8, batch 4,096) | measured | met |", "|---|---|---|"]
    lines += [f"| {name} | {value} | {'yes' if ok else 'no'} |" for name, value, ok in targets]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
