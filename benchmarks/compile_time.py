"""What the cold compile of ``run_batch`` spends its time on (paper scenario, N = 3, M = 8).

    python benchmarks/compile_time.py               # two XLA host devices, batch 4,096
    python benchmarks/compile_time.py --devices 1

Prints, in seconds of wall and of process CPU time: tracing and lowering of
:func:`jaxherd.batch.run_batch` apart from XLA's compilation of it, and the
compilation of its parts each as a program of its own: one 64-lane block of the
whole (capture-stage) step, one of the escort-only step, and the reset (the
initial states of 64 lanes). The parts add up to more than their sum in
``run_batch`` where XLA shares work between them, less where the queues around
them cost.
"""

from __future__ import annotations

import argparse
import os
import time


def _parse():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--devices", type=int, default=2, help="XLA host devices (default 2)")
    p.add_argument("--batch", type=int, default=4096)
    return p.parse_args()


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None:
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + f" --xla_force_host_platform_device_count={ARGS.devices}")

import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxherd import batch, scenarios, sim  # noqa: E402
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


def main():
    config = Config()
    n = ARGS.batch
    params = batch.broadcast_params(scenarios.scenario_params("paper"), n)
    keys = batch.episode_keys(0, 0, np.arange(n))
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
