"""Where a defender-step goes at each team size: capture and escort stages apart.

    python benchmarks/stages_by_n.py                 # N = 3, 4, 5, 6, 8
    python benchmarks/stages_by_n.py --n 3 5 --lanes-batch 1024

For each N (paper scenario, M = 8) prints, per env-step and per defender-step:

- the capture-stage step and the escort-only step, jitted and vmapped over
  lanes of ``batch.CPU_LANES`` episodes as :func:`jaxherd.batch.run_batch` steps
  them, on one device (process CPU time, so a shared machine's other jobs count
  less than in wall time);
- the exact or Hungarian assignment alone (:func:`jaxherd.capture.assign`
  vmapped over the lanes), which every lane computed every capture period before
  :func:`jaxherd.capture.reassign` gathered the lanes whose pursuit-circle event
  fired;
- the share of alive env-steps that are capture periods, and the whole rollout's
  process CPU time per alive defender-step, from ``run_batch`` (one device) of
  ``--share-batch`` paper episodes, compiled and then timed warm.

``--kernels`` prints the escort-only block's kernel profile at each N instead
(``profile_step.kernel_profile``: its kernel count, their summed time a period and
the slowest five); ``--cost`` prints XLA's cost model instead (flops per env-step of the whole step,
the escort-only step and the assignment, one episode, nothing timed).

To compare two checkouts, run it with each on ``PYTHONPATH`` in turn (the script
needs only ``capture.assign``, which both have).
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np
from layout import cpu_seconds  # benchmarks/ is the script's directory

from jaxherd import batch, capture, design, geometry, scenarios, sim
from jaxherd.types import Config, make_params


def stage_ns(config: Config, n_batch: int, periods: int = 50):
    """ns per env-step of the capture-stage step (periods 0..49, all capture) and of the
    escort-only step (from period 300), in lanes of ``batch.CPU_LANES``, one device."""
    p = make_params()
    lanes = batch.CPU_LANES
    keys = batch.episode_keys(0, 0, np.arange(n_batch)).reshape(-1, lanes)
    states = jax.vmap(jax.vmap(lambda k: scenarios.paper_state(k, config, p)))(keys)

    def advancer(escort_only):
        vstep = jax.vmap(lambda k, s: sim.step(k, s, config, p, escort_only=escort_only))
        return jax.jit(lambda s: jax.lax.map(
            lambda ks: jax.lax.fori_loop(0, periods, lambda _, s: vstep(ks[0], s), ks[1]), (keys, s)))

    full, escort_only = advancer(False), advancer(True)
    capture_s = cpu_seconds(full, states, reps=3)
    later = states
    for _ in range(300 // periods):
        later = full(later)
    escort_s = cpu_seconds(escort_only, jax.block_until_ready(later), reps=3)
    per = periods * n_batch
    return capture_s / per * 1e9, escort_s / per * 1e9


def assign_ns(config: Config, n_batch: int, reps_inner: int = 50):
    """ns per env-step of :func:`jaxherd.capture.assign` alone, vmapped over lanes of
    ``batch.CPU_LANES`` (what the capture step computes every period of every lane)."""
    p = make_params()
    lanes = batch.CPU_LANES
    keys = batch.episode_keys(0, 0, np.arange(n_batch)).reshape(-1, lanes)
    states = jax.vmap(jax.vmap(lambda k: scenarios.paper_state(k, config, p)))(keys)
    dsn = design.design(p.alpha_hat, p.K_p, p.eps_P, p.V_A, p.V_D, config.N)

    def one(x_A, x_D):
        return capture.assign(config, x_D, geometry.formation_targets(x_A, dsn.eps_D, config.N), p.V_D)

    vone = jax.vmap(one)

    def loop(xs):
        x_A, x_D = xs

        def body(i, acc):
            return acc + vone(x_A + 1e-3 * i, x_D)
        return jax.lax.fori_loop(0, reps_inner, body, jnp.zeros(x_D.shape[:2], jnp.int32))

    run = jax.jit(lambda x_A, x_D: jax.lax.map(loop, (x_A, x_D)))
    seconds = cpu_seconds(run, states.x_A, states.x_D, reps=3)
    return seconds / (reps_inner * n_batch) * 1e9


def rollout(config: Config, n_batch: int):
    """Of a ``run_batch`` of ``n_batch`` paper episodes: the share of alive env-steps in the
    capture stage and the process CPU ns per alive defender-step (warm, best of three)."""
    keys = batch.episode_keys(0, 0, np.arange(n_batch))
    params = batch.broadcast_params(make_params(), n_batch)
    seconds = cpu_seconds(lambda: batch.run_batch(keys, config, params), reps=3)
    out = batch.run_batch(keys, config, params)
    steps = np.asarray(out.steps)
    escort = np.rint(np.asarray(out.escort_time) / config.dt).astype(int)
    return float((steps - escort).sum() / steps.sum()), seconds / (steps.sum() * config.N) * 1e9


def step_flops(config: Config):
    """XLA's cost-model flops of the whole step, the escort-only step and the assignment (one episode)."""
    from profile_step import cost  # benchmarks/ is the script's directory

    p = make_params()
    key = batch.episode_key(0, 0, 0)
    s = scenarios.paper_state(key, config, p)
    dsn = design.design(p.alpha_hat, p.K_p, p.eps_P, p.V_A, p.V_D, config.N)
    targets = geometry.formation_targets(s.ctrl.r_pc, dsn.eps_D, config.N)
    return (cost(lambda k, s: sim.step(k, s, config, p), key, s)[0],
            cost(lambda k, s: sim.step(k, s, config, p, escort_only=True), key, s)[0],
            cost(lambda x, t: capture.assign(config, x, t, p.V_D), s.x_D, targets)[0])


def kernel_rows(ns):
    from profile_step import kernel_profile  # benchmarks/ is the script's directory

    for n in ns:
        rows, total, kernels = kernel_profile(config=Config(N=n), reps=10)
        slowest = ", ".join(f"{name} {us:.1f} ({op})" for name, us, _, op in rows[:5])
        print(f"N = {n}: {kernels} kernels, {total:.0f} us per period; slowest: {slowest}", flush=True)


def cost_rows(ns):
    print("| N | whole step [flops] | escort-only step [flops] | per defender | assignment [flops] |")
    print("|---|---|---|---|---|")
    for n in ns:
        whole, escort, assign = step_flops(Config(N=n))
        print(f"| {n} | {whole} | {escort} | {escort / n:.0f} | {assign} |", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[3, 4, 5, 6, 8])
    ap.add_argument("--lanes-batch", type=int, default=512, help="episodes in the stage timings")
    ap.add_argument("--share-batch", type=int, default=512, help="episodes of the whole-rollout run")
    ap.add_argument("--stages", action=argparse.BooleanOptionalAction, default=True,
                    help="time the stages and the assignment (--no-stages: the rollout alone)")
    ap.add_argument("--cost", action="store_true", help="XLA's cost model only")
    ap.add_argument("--kernels", action="store_true", help="the escort-only block's kernel profile only")
    args = ap.parse_args()
    if args.cost or args.kernels:
        (cost_rows if args.cost else kernel_rows)(args.n)
        return
    print("| N | capture step [ns/env-step] | escort step [ns/env-step] | assignment alone [ns/env-step] "
          "| capture share | weighted [ns/defender-step] | rollout [CPU ns/defender-step] |")
    print("|---|---|---|---|---|---|---|")
    for n in args.n:
        config = Config(N=n)
        cap, esc, asg = (*stage_ns(config, args.lanes_batch), assign_ns(config, args.lanes_batch)) \
            if args.stages else (np.nan, np.nan, np.nan)
        share, whole = rollout(config, args.share_batch)
        weighted = (share * cap + (1 - share) * esc) / n
        print(f"| {n} | {cap:.0f} | {esc:.0f} | {asg:.0f} | {share:.3f} | {weighted:.0f} | {whole:.0f} |",
              flush=True)


if __name__ == "__main__":
    main()
