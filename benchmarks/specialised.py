"""The step specialised to a run's strategies and obstacle kinds against the general step.

    python benchmarks/specialised.py                 # ~3 minutes
    XLA_FLAGS=--xla_cpu_max_isa=AVX python benchmarks/specialised.py --no-timing

Prints two markdown tables for the paper scenario (one strategy, static and
sine obstacles: :func:`jaxherd.batch.specialised_config`):

- agreement: three 512-episode cells (1,500-period horizon) run with both
  steps; the episodes whose summary differs in any field, and the outcome
  counts of each. Run with ``--xla_cpu_max_isa=AVX`` (no FMA instructions)
  it shows that the differences come from XLA contracting other
  multiply-adds into FMAs in the two programs' fusions;
- speed: ``run_batch`` on 4,096 episodes, compile apart, the two programs
  alternated ``--reps`` times on ``--devices`` XLA host devices.
"""

from __future__ import annotations

import argparse
import os
import time


def _parse():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--reps", type=int, default=3, help="alternations of the two programs (default 3)")
    p.add_argument("--devices", type=int, default=2, help="XLA host devices (default 2: one per core)")
    p.add_argument("--no-timing", action="store_true", help="the agreement table only")
    return p.parse_args()


ARGS = _parse()
os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                           + f" --xla_force_host_platform_device_count={ARGS.devices}")

import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxherd import batch, scenarios  # noqa: E402
from jaxherd.types import OUTCOMES, Config  # noqa: E402

CELLS = (("paper", {}), ("paper", {"alpha_hat": 0.8, "beacon_speed": 2.0}), ("paper", {"K_p": 2.5}))


def agreement():
    print("| cell | episodes differing | outcomes, general | outcomes, specialised |")
    print("|---|---|---|---|")
    for cell, (scenario, overrides) in enumerate(CELLS):
        params = scenarios.scenario_params(scenario, **overrides)
        runs = [batch.run_cell(scenario, Config(horizon=1500), params, 512, seed=1, cell=cell, specialise=s)
                for s in (False, True)]
        differ = np.zeros(512, bool)
        for field in runs[0]:
            a, b = runs[0][field], runs[1][field]
            differ |= ~((a == b) | (np.isnan(a.astype(float)) & np.isnan(b.astype(float))))
        counts = [", ".join(f"{OUTCOMES[k]} {n}" for k, n in enumerate(np.bincount(r["outcome"], minlength=7))
                            if n) for r in runs]
        label = ", ".join(f"{k} {v}" for k, v in overrides.items()) or "defaults"
        print(f"| {label} | {int(differ.sum())} of 512 | {counts[0]} | {counts[1]} |")


def timing():
    params = batch.broadcast_params(scenarios.scenario_params("paper"), 4096)
    keys = batch.episode_keys(0, 0, np.arange(4096))
    general = Config()
    programs = {}
    for name, config in (("general", general), ("specialised",
                         batch.specialised_config(general, "paper", params.weights))):
        t0 = time.perf_counter()
        programs[name] = batch.run_batch.lower(keys, config, params, "paper").compile()
        compile_s = time.perf_counter() - t0
        jax.block_until_ready(programs[name](keys, params))
        programs[name] = (programs[name], compile_s, [])
    for _ in range(ARGS.reps):
        for compiled, _, rates in programs.values():
            t0 = time.perf_counter()
            out = jax.block_until_ready(compiled(keys, params))
            rates.append(int(np.asarray(out.steps).sum()) / (time.perf_counter() - t0))
    print("\n| step | alive env-steps/s, each run | compile [s] |")
    print("|---|---|---|")
    for name, (_, compile_s, rates) in programs.items():
        print(f"| {name} | {', '.join(f'{r / 1e6:.3f} M' for r in rates)} | {compile_s:.1f} |")


if __name__ == "__main__":
    agreement()
    if not ARGS.no_timing:
        timing()
