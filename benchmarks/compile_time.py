"""What the cold compile of ``run_batch`` spends its time on (paper scenario, N = 3, M = 8).

    python benchmarks/compile_time.py               # two XLA host devices, batch 4,096
    python benchmarks/compile_time.py --devices 1
    python benchmarks/compile_time.py --reset       # the reset's parts, each compiled alone
    python benchmarks/compile_time.py --only reset  # one program, nothing printed (time the process)

Prints, in seconds of wall and of process CPU time: tracing and lowering of
:func:`jaxherd.batch.run_batch` apart from XLA's compilation of it, and the
compilation of its parts each as a program of its own: one 64-lane block of the
whole (capture-stage) step, one of the escort-only step, and the reset (the
initial states of 64 lanes). The parts add up to more than their sum in
``run_batch`` where XLA shares work between them, less where the queues around
them cost.

``--reset`` compiles instead the reset (the paper world's initial states of 64
lanes, as ``run_batch`` vmaps :func:`jaxherd.scenarios.scenario_state`) and each
of its parts alone, vmapped over the same lanes: the threefry draws of the
attacker's traits and the area radii, the obstacles' (jitter and phases), the
obstacle motion at t = 0 and t = dt, the agent-obstacle geometry, the
controller's ``init`` (the design and the first assignment), and for scale one
threefry draw and one counter-based hash; with the ``while`` loops of each
compiled program (each ``jax.random`` call is one on the CPU).
"""

from __future__ import annotations

import argparse
import os
import time


def _parse():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--devices", type=int, default=2, help="XLA host devices (default 2)")
    p.add_argument("--batch", type=int, default=4096)
    p.add_argument("--reset", action="store_true", help="the reset's parts instead")
    p.add_argument("--only", choices=("run_batch", "reset"),
                   help="compile that program alone and print nothing (to time the whole process)")
    return p.parse_args()


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None:
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + f" --xla_force_host_platform_device_count={ARGS.devices}")

import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxherd import attackers, batch, controllers, numerics, scenarios, sim, world  # noqa: E402
from jaxherd.types import Config  # noqa: E402


class Clock:
    """Wall and process CPU seconds since it was made."""

    def __init__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def read(self):
        return time.perf_counter() - self.wall, time.process_time() - self.cpu


def parts(config: Config, lanes: int = batch.CPU_LANES):
    """(name, lowered program) of run_batch's parts, each on ``lanes`` lanes."""
    p = batch.broadcast_params(scenarios.scenario_params("paper"), lanes)
    keys = batch.episode_keys(0, 0, np.arange(lanes))
    vstate = jax.vmap(lambda k, q: scenarios.scenario_state("paper", k, config, q))
    s = jax.eval_shape(vstate, keys, p)

    def block(escort_only):
        vstep = jax.vmap(lambda k, s, q: sim.step(k, s, config, q, escort_only=escort_only))
        return jax.jit(lambda k, s, q: jax.lax.fori_loop(0, batch.BLOCK, lambda _, s: vstep(k, s, q), s))

    return [("whole-step block", block(False).lower(keys, s, p)),
            ("escort-only block", block(True).lower(keys, s, p)),
            ("reset", jax.jit(vstate).lower(keys, p))]


def reset_parts(config: Config, lanes: int = batch.CPU_LANES):
    """(name, jitted function, arguments) of the reset's parts, vmapped over ``lanes`` lanes."""
    p = batch.broadcast_params(scenarios.scenario_params("paper"), lanes)
    keys = batch.episode_keys(0, 0, np.arange(lanes))

    def draws(k, q):  # what scenarios.paper_state draws besides the obstacles
        u = jax.random.uniform(jax.random.fold_in(k, 2), (2,), q.V_A.dtype)
        return attackers.sample_traits(jax.random.fold_in(k, 1), q), u

    obstacles = jax.vmap(lambda k, q: scenarios.paper_obstacles(k, config, q))
    obs = jax.eval_shape(obstacles, keys, p)
    s = jax.eval_shape(jax.vmap(lambda k, q: scenarios.scenario_state("paper", k, config, q)), keys, p)
    controller = controllers.get(config.controller)

    def motion(o):
        t = jax.numpy.asarray(config.dt, o.c0.dtype)
        return (world.obstacle_centres(o, 0.0 * t, config.obstacle_kinds),
                world.obstacle_centres(o, t, config.obstacle_kinds))

    def init(k, s, q):
        return controller.init(controllers.controller_key(k, controller), sim.observe(s, config),
                               sim.controller_params(controller, q, s.x_D.dtype), controller.options(config))

    return [
        ("the whole reset", jax.vmap(lambda k, q: scenarios.scenario_state("paper", k, config, q)),
         (keys, p)),
        ("traits and area draws (threefry)", jax.vmap(draws), (keys, p)),
        ("obstacle draws (threefry)", obstacles, (keys, p)),
        ("obstacle motion, t = 0 and dt", jax.vmap(motion), (obs,)),
        ("agent-obstacle geometry", jax.vmap(lambda s: world.agent_geometry(s.x_A, s.x_D, s.centres,
                                                                            s.obstacles)), (s,)),
        ("controller init (design, first assignment)", jax.vmap(init), (keys, s, p)),
        ("one threefry draw: uniform of fold_in", jax.vmap(
            lambda k: jax.random.uniform(jax.random.fold_in(k, 2), (2,))), (keys,)),
        ("one counter hash (numerics.hash_uniform)", jax.vmap(
            lambda k: numerics.hash_uniform(*sim._key_words(k), np.arange(2, dtype=np.uint32))), (keys,)),
    ]


def reset_main():
    print(f"| reset part ({batch.CPU_LANES} lanes) | compile wall [s] | compile CPU [s] | while loops |")
    print("|---|---|---|---|")
    for name, fn, args in reset_parts(Config()):
        low = jax.jit(fn).lower(*args)
        clock = Clock()
        compiled = low.compile()
        wall, cpu = clock.read()
        loops = compiled.as_text().count(" while(")  # each threefry call is one
        print(f"| {name} | {wall:.2f} | {cpu:.2f} | {loops} |", flush=True)


def main():
    if ARGS.reset:
        reset_main()
        return
    config = Config()
    n = ARGS.batch
    params = batch.broadcast_params(scenarios.scenario_params("paper"), n)
    keys = batch.episode_keys(0, 0, np.arange(n))
    if ARGS.only == "reset":
        _, fn, args = reset_parts(config)[0]
        jax.jit(fn).lower(*args).compile()
        return
    if ARGS.only == "run_batch":
        batch.run_batch.lower(keys, config, params, "paper").compile()
        return
    rows = []
    clock = Clock()
    lowered = batch.run_batch.lower(keys, config, params, "paper")
    rows.append(("run_batch: trace and lower", clock.read()))
    clock = Clock()
    lowered.compile()
    rows.append(("run_batch: XLA compile", clock.read()))
    for name, low in parts(config):
        clock = Clock()
        low.compile()
        rows.append((f"{name}: XLA compile", clock.read()))
    print(f"| part (batch {n}, {jax.device_count()} devices) | wall [s] | process CPU [s] |")
    print("|---|---|---|")
    for name, (wall, cpu) in rows:
        print(f"| {name} | {wall:.2f} | {cpu:.2f} |")


if __name__ == "__main__":
    main()
